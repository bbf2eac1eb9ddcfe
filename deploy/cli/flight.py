"""`skyservo demo | stack | sim | goto | engage | release`: fly a scene, keep a stack up, the sim alone,
a goal by hand, and the operator's two requests to vehicle_io."""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from pathlib import Path

from common import config
from deploy.args import (
    DEFAULT_SCENE,
    RECORD_HELP,
    SCENE_HELP,
    SECURE_HELP,
    VEHICLE_HELP,
    StartupFailed,
    UsageError,
    finite,
    out_dir,
    positive,
)


@contextlib.contextmanager
def running(stack):
    """A started Stack, stopped on exit; a stack that does not come up is a StartupFailed, one line.
    (Stack.start stops whatever it started before it raises.)"""
    try:
        stack.start()
    except (RuntimeError, TimeoutError, OSError) as e:
        raise StartupFailed(str(e)) from None  # "router did not come up on ...", "stack did not come up: ..."
    try:
        yield stack
    finally:
        stack.stop()


def recording(cfg: dict, path, session=None, scene=None, log_dir: Path | None = None):
    """Record the vehicle's topics into `path` (None: nothing) while the block runs; what was written, a
    table of channels, goes to log_dir/recorder.log (else stdout). `skyservo replay --summary` reads it back."""
    from deploy.recording.recorder import recording

    def say(text: str) -> None:
        if log_dir is None:
            print(text, flush=True)
        else:
            with open(Path(log_dir) / "recorder.log", "a", encoding="utf-8") as f:
                f.write(text + "\n")
    return recording(cfg, path, session, scene, say=say)



def _demo(args, cfg) -> int:
    from deploy.stack.launcher import GaveUp, Stack, with_vehicle
    from deploy.stack.speed import SpeedError, with_speed
    cfg = with_vehicle(cfg, args.vehicle)
    if args.speed is not None:
        try:
            cfg = with_speed(cfg, args.speed)
        except SpeedError as e:
            raise UsageError(f"--speed: {e}") from None
    from deploy.report import FrameRecorder, SimProgress, plot_trajectory, summary_line
    from sim_bridge.scene import load_scene
    scene = load_scene(args.scene)  # fail before starting anything on a bad file
    out = out_dir(args.out)
    t0 = time.monotonic()
    with running(Stack(cfg, args.scene, out, echo=True)) as stack, \
            recording(cfg, out / "flight.mcap" if args.record else None, stack.session, scene, out / "logs"):
        # frames.gif and commands.csv stream to disk as the flight goes: memory stays bounded
        lam = float(cfg["control"]["policy"]["lam"])  # the GIF labels what control flies
        rec = FrameRecorder(stack.session, cfg["vehicle"], gif_path=out / "frames.gif",
                            commands_path=out / "commands.csv", lam=lam)
        try:
            with SimProgress(stack.session, cfg["vehicle"], scene.time_limit_s, cfg["timing"]["mode"]) as bar:
                def observe():
                    rec.poll()
                    bar.poll()
                try:
                    result = stack.fly(scene, on_done_timeout_s=args.timeout, observer=observe)
                except GaveUp as e:  # a service in a crash loop: the vehicle hovers, the stack stops cleanly
                    result = {"scene": scene.name, "success": False, "gave_up": str(e),
                              "supervisor": stack.supervision()}
                    (out / "result.json").write_text(json.dumps(result, indent=2))
                    print(f"skyservo demo: {e}; stopped (logs in {out / 'logs'})", file=sys.stderr)
                    return 1
            rec.poll()
        finally:
            rec.close()
        result["services"] = stack.stats()
    plot_trajectory(scene, out / "trajectory.csv", result, out / "trajectory.png")
    result["demo_wall_time_s"] = round(time.monotonic() - t0, 2)
    (out / "result.json").write_text(json.dumps(result, indent=2))
    print(summary_line(scene.name, result))
    return 0 if result["success"] else 1


def _stack(args, cfg) -> int:
    from deploy.stack.launcher import GaveUp, Stack, with_vehicle
    from sim_bridge.scene import load_scene
    cfg = with_vehicle(cfg, args.vehicle)
    scene = load_scene(args.scene)  # fail before starting anything on a bad file
    if args.port is not None and not 0 < args.port < 65536:
        raise UsageError(f"--port {args.port}: expected 1..65535")
    with running(Stack(cfg, args.scene, out_dir(args.out), port=args.port, echo=True)) as stack, \
            recording(cfg, args.record, stack.session, scene):
        print(f"stack up on {stack.endpoint} (vehicle {cfg['vehicle']}); Ctrl-C stops it", flush=True)
        if args.fly:
            print(json.dumps(stack.fly(scene, on_done_timeout_s=3600)))
            return 0
        try:
            # the supervisor restarts dead services; the stack ends when it gives up or the sim dies
            while stack.procs["sim_bridge"].poll() is None:
                stack.check()
                time.sleep(0.5)
        except KeyboardInterrupt:
            return 0
        except GaveUp as e:
            print(f"skyservo stack: {e}; stopping", file=sys.stderr)
            return 1
    print(f"skyservo stack: sim_bridge exited: {stack.last_log_line('sim_bridge')}", file=sys.stderr)
    return 1


def _sim(args, cfg) -> int:
    """The simulator alone, in real time, as a PX4 vehicle on a MAVLink link; the camera stays on Zenoh."""
    import copy

    from sim_bridge.scene import load_scene
    scene = load_scene(args.scene)  # fail before starting anything on a bad file
    out = out_dir(args.out)
    link = f"PX4 autopilot (system {cfg['sim']['mavlink_system_id']}) on MAVLink {args.mavlink}"
    if args.router:  # a router runs already: this process becomes the sim
        from sim_bridge.__main__ import run
        argv = ["--scene", str(args.scene), "--out", str(out), "--mavlink", args.mavlink, "--autostart",
                "--router", args.router, "--timing", "realtime"]
        argv += ["--config", args.config] if args.config else []
        argv += ["--vehicle-id", args.vehicle_id] if args.vehicle_id else []
        argv += [a for item in args.set for a in ("--set", item)]
        print(f"sim on Zenoh router {args.router} (vehicle {cfg['vehicle']}), {link}; Ctrl-C stops it", flush=True)
        with recording(cfg, args.record, scene=scene):
            run(argv)
        return 0
    from deploy.stack.launcher import Stack
    cfg = copy.deepcopy(cfg)
    cfg["sim"]["mavlink"] = args.mavlink
    cfg["timing"]["mode"] = "realtime"
    with running(Stack(cfg, args.scene, out, services=("sim_bridge",),
                        extra_args={"sim_bridge": ["--autostart"]})) as stack, \
            recording(cfg, args.record, stack.session, scene):
        print(f"sim up on Zenoh router {stack.endpoint} (vehicle {cfg['vehicle']}), {link}; logs in "
              f"{out / 'logs'}; Ctrl-C stops it", flush=True)
        try:
            while all(p.poll() is None for p in stack.procs.values()):
                time.sleep(0.5)
        except KeyboardInterrupt:
            return 0
    print(f"sim_bridge exited; see {out / 'logs' / 'sim_bridge.log'}", file=sys.stderr)
    return 1



def control_counters(session, vehicle: str, timeout_s: float) -> dict | None:
    """Control's counters from its stats queryable, or None when no control answered."""
    from common import keys
    from common.messages import DecodeError, Stats, decode
    for reply in session.get(keys.stats(vehicle, "control"), timeout=max(timeout_s, 0.05)):
        if reply.ok is not None:
            try:
                return decode(reply.ok.payload.to_bytes(), Stats).counters
            except DecodeError:
                continue
    return None


def _goto(args, cfg) -> int:
    """Publish a goal and wait until control has taken it: its goal.accepted counter goes up (or
    its rejected.goal does, or nothing answers within --timeout)."""
    import zenoh

    from common.bus import open_session
    from common.keys import key
    from common.messages import Goal, Header, encode, goal_problem
    vehicle, router = cfg["vehicle"], cfg["zenoh"]["router"]
    goal = Goal(header=Header(vehicle, 0, time.time_ns(), "wgs84"), lat_deg=args.lat, lon_deg=args.lon,
                alt_amsl=args.alt, radius_m=args.radius)
    bad = goal_problem(goal)
    if bad:
        option = {"latitude": "--lat", "longitude": "--lon", "altitude": "--alt", "radius": "--radius"}
        raise UsageError(f"{option.get(bad.split()[0], '--lat/--lon/--alt/--radius')}: {bad}")
    what = f"{args.lat} {args.lon} {args.alt} m AMSL, radius {args.radius} m"
    payload = encode(goal)
    with open_session(cfg) as s:
        # the latch: a control that (re)starts while we run asks for the goal instead of missing it
        latch = s.declare_queryable(key(vehicle, "goal"), lambda q: q.reply(key(vehicle, "goal"), payload))
        deadline = time.monotonic() + args.timeout
        before = control_counters(s, vehicle, min(1.0, args.timeout))
        while before is None and time.monotonic() < deadline:  # control may be starting: ask again
            time.sleep(0.1)
            before = control_counters(s, vehicle, min(1.0, deadline - time.monotonic()))
        if before is None:
            print(f"skyservo goto: no control answered on {router} for vehicle {vehicle} within {args.timeout:g} s; "
                  f"goal not sent", file=sys.stderr)
            return 1
        accepted, rejected = before.get("goal.accepted", 0), before.get("rejected.goal", 0)
        now = before
        sent = -math.inf
        while time.monotonic() < deadline:
            if time.monotonic() - sent >= 1.0:  # again now and then: latest-value, taking it twice is harmless
                s.put(key(vehicle, "goal"), payload, congestion_control=zenoh.CongestionControl.BLOCK)
                sent = time.monotonic()
            time.sleep(0.05)
            now = control_counters(s, vehicle, min(0.5, max(deadline - time.monotonic(), 0.05))) or now
            if now.get("goal.accepted", 0) > accepted:
                print(f"goal accepted by control (vehicle {vehicle} on {router}): {what}", flush=True)
                if args.hold:
                    print("holding the goal for a control that restarts; Ctrl-C ends", flush=True)
                    try:
                        while True:
                            time.sleep(0.5)
                    except KeyboardInterrupt:
                        pass
                    finally:
                        latch.undeclare()
                return 0
            if now.get("rejected.goal", 0) > rejected:
                print(f"skyservo goto: control did not accept the goal (rejected.goal: {now['rejected.goal']}; "
                      f"see control's log): {what}", file=sys.stderr)
                return 1
    print(f"skyservo goto: control did not accept the goal within {args.timeout:g} s (goal.accepted stayed "
          f"{now.get('goal.accepted', 0)}, rejected.goal {now.get('rejected.goal', 0)}): {what}", file=sys.stderr)
    return 1


def _request(args, cfg) -> int:
    """engage / release: what an operator sends vehicle_io on a real vehicle; waits for its answer."""
    from common.bus import open_session
    from deploy.stack.launcher import request_vehicle
    with open_session(cfg) as s:
        try:
            st = request_vehicle(s, cfg["vehicle"], args.cmd, args.timeout)
        except RuntimeError as e:
            print(f"skyservo {args.cmd}: {e} (vehicle {cfg['vehicle']} on {cfg['zenoh']['router']})", file=sys.stderr)
            return 1
    done = st.engaged if args.cmd == "engage" else (not st.engaged or st.link == "sim")  # the sim needs no engage
    if not done or st.error:
        print(f"skyservo {args.cmd}: failed: {st.error or 'the autopilot did not follow'}", file=sys.stderr)
        return 1
    print(f"{args.cmd}: {st.autopilot_mode or 'sim'}, {'armed' if st.armed else 'disarmed'}, link {st.link}")
    return 0




def add_parsers(sub) -> dict:
    """Register demo, stack, sim, goto, engage and release; returns each command's function."""
    d = sub.add_parser("demo", help="start the stack, fly one scene, write results, stop everything")
    d.add_argument("--scene", default=str(DEFAULT_SCENE), help=SCENE_HELP)
    d.add_argument("--out", default="out/demo", help="output folder (created)")
    d.add_argument("--timeout", type=positive, default=900.0, help="wall-clock limit for the flight [s]")
    d.add_argument("--speed", type=positive, default=None, help="cruise speed [m/s], with the limits that must "
                   "follow it raised from their defaults (refused above one you set) (default: the config's, 2)")
    d.add_argument("--secure", metavar="DIR", help=SECURE_HELP)
    d.add_argument("--record", action=argparse.BooleanOptionalAction, default=True,
                   help="record the flight into OUT/flight.mcap (docs/recording.md)")
    s = sub.add_parser("stack", help="start router and services and keep them running")
    s.add_argument("--scene", default=str(DEFAULT_SCENE), help=SCENE_HELP + " the sim loads")
    s.add_argument("--out", default="out/stack", help="output folder (created): logs/, config.yaml, the flight")
    s.add_argument("--port", type=int, default=None, help="router port on 127.0.0.1 (default: a free one)")
    s.add_argument("--fly", action="store_true", help="publish the scene goal, fly once, print the result, exit")
    s.add_argument("--secure", metavar="DIR", help=SECURE_HELP)
    s.add_argument("--record", metavar="FILE.mcap", help=RECORD_HELP)
    m = sub.add_parser("sim", help="run only the simulator, in real time, as a PX4 vehicle on a MAVLink link "
                       "(camera on Zenoh); starts its own router unless --router is given")
    m.add_argument("--scene", default=str(DEFAULT_SCENE), help=SCENE_HELP)
    m.add_argument("--mavlink", default="udpout:127.0.0.1:14540", metavar="URL",
                   help="the link: udpout:HOST:PORT (send to a peer listening there, e.g. MAVSDK's udpin://), "
                   "udpin:HOST:PORT, tcp:, tcpin: or a serial device")
    m.add_argument("--out", default="out/sim", help="output folder (created): logs/, the flight")
    m.add_argument("--record", metavar="FILE.mcap", help=RECORD_HELP)
    g = sub.add_parser("goto", help="send control a GPS goal by hand and wait until control accepts it",
                       description="Publish a WGS84 goal on mission/goal and wait until control counts it as "
                       "accepted (its stats' goal.accepted). Exit 0 accepted, 1 refused or nobody answered, "
                       "2 a bad value.")
    g.add_argument("--lat", type=finite, required=True, help="latitude [deg], -90..90")
    g.add_argument("--lon", type=finite, required=True, help="longitude [deg], -180..180")
    g.add_argument("--alt", type=finite, required=True, help="altitude [m above mean sea level], -500..10000")
    g.add_argument("--radius", type=finite, default=3.0, help="reached within this distance [m], (0, 1000]")
    g.add_argument("--timeout", type=positive, default=5.0,
                   help="how long to wait for control to answer and accept [s]")
    g.add_argument("--hold", action="store_true", help="after acceptance, keep answering the goal's queryable "
                   "until Ctrl-C, so a control that restarts resumes the mission")
    e = [sub.add_parser(a, help=h) for a, h in (("engage", "ask vehicle_io to take control of the autopilot "
                                                 "(PX4: OFFBOARD + arm; ArduPilot: GUIDED + arm + take-off)"),
                                                ("release", "ask vehicle_io to stop commanding (autopilot holds)"))]
    for p in e:
        p.add_argument("--timeout", type=positive, default=30.0, help="how long to wait for vehicle_io's answer [s]")
    for p in (d, s):
        p.add_argument("--vehicle", default="sim", choices=["sim", "mavlink"], help=VEHICLE_HELP)
    for p in (d, s):
        config.add_arguments(p, router=False)  # these start their own router on a free port
    config.add_arguments(m, router="an existing Zenoh router to join, e.g. tcp/127.0.0.1:7447 (default: start one)")
    for p in (g, *e):
        config.add_arguments(p)
    return {"demo": _demo, "stack": _stack, "sim": _sim, "goto": _goto, "engage": _request, "release": _request}
