"""`skyservo`: demo, stack, sim, router, goto, bench, latency, scenes, saliency — the one entry point."""
from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

from common import config

DEFAULT_SCENE = Path(__file__).resolve().parents[1] / "scenes" / "default.yaml"


def _demo(args, cfg) -> int:
    from deploy.launcher import Stack, with_vehicle
    cfg = with_vehicle(cfg, args.vehicle)
    from deploy.report import FrameRecorder, SimProgress, plot_trajectory, summary_line, write_gif
    from sim_bridge.scene import load_scene
    scene = load_scene(args.scene)  # fail before starting anything on a bad file
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with Stack(cfg, args.scene, out) as stack:
        rec = FrameRecorder(stack.session, cfg["vehicle"])
        with SimProgress(stack.session, cfg["vehicle"], scene.time_limit_s, cfg["timing"]["mode"]) as bar:
            def observe():
                rec.poll()
                bar.poll()
            result = stack.fly(scene, on_done_timeout_s=args.timeout, observer=observe)
        rec.poll()
        result["services"] = stack.stats()
    write_gif(rec.pairs, out / "frames.gif", lam=float(cfg["control"]["policy"].get("lam", 10.0)))
    rec.write_commands(out / "commands.csv")
    plot_trajectory(scene, out / "trajectory.csv", result, out / "trajectory.png")
    result["demo_wall_time_s"] = round(time.monotonic() - t0, 2)
    (out / "result.json").write_text(json.dumps(result, indent=2))
    print(summary_line(scene.name, result))
    return 0 if result["success"] else 1


def _stack(args, cfg) -> int:
    from deploy.launcher import Stack, with_vehicle
    cfg = with_vehicle(cfg, args.vehicle)
    stack = Stack(cfg, args.scene, Path(args.out), port=args.port)
    with stack:
        print(f"stack up on {stack.endpoint} (vehicle {cfg['vehicle']}); Ctrl-C stops it", flush=True)
        if args.fly:
            from sim_bridge.scene import load_scene
            print(json.dumps(stack.fly(load_scene(args.scene), on_done_timeout_s=3600)))
            return 0
        try:
            while all(p.poll() is None for p in stack.procs.values()):
                time.sleep(0.5)
        except KeyboardInterrupt:
            pass
    return 0


def _sim(args, cfg) -> int:
    """The simulator alone, in real time, as a PX4 vehicle on a MAVLink link; the camera stays on Zenoh."""
    import copy
    from sim_bridge.scene import load_scene
    load_scene(args.scene)  # fail before starting anything on a bad file
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    link = f"PX4 autopilot (system {cfg['sim']['mavlink_system_id']}) on MAVLink {args.mavlink}"
    if args.router:  # a router runs already: this process becomes the sim
        from sim_bridge.__main__ import run
        argv = ["--scene", str(args.scene), "--out", str(out), "--mavlink", args.mavlink, "--autostart",
                "--router", args.router, "--timing", "realtime"]
        argv += ["--config", args.config] if args.config else []
        argv += ["--vehicle-id", args.vehicle_id] if args.vehicle_id else []
        argv += [a for item in args.set for a in ("--set", item)]
        print(f"sim on Zenoh router {args.router} (vehicle {cfg['vehicle']}), {link}; Ctrl-C stops it", flush=True)
        run(argv)
        return 0
    from deploy.launcher import Stack
    cfg = copy.deepcopy(cfg)
    cfg["sim"]["mavlink"] = args.mavlink
    cfg["timing"]["mode"] = "realtime"
    with Stack(cfg, args.scene, out, services=("sim_bridge",), extra_args={"sim_bridge": ["--autostart"]}) as stack:
        print(f"sim up on Zenoh router {stack.endpoint} (vehicle {cfg['vehicle']}), {link}; logs in "
              f"{out / 'logs'}; Ctrl-C stops it", flush=True)
        try:
            while all(p.poll() is None for p in stack.procs.values()):
                time.sleep(0.5)
        except KeyboardInterrupt:
            return 0
    print(f"sim_bridge exited; see {out / 'logs' / 'sim_bridge.log'}", file=sys.stderr)
    return 1


def _bench(args, cfg) -> int:
    from deploy.bench import METHODS, run_bench, scene_files
    methods = [m for m in args.methods.split(",") if m]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        raise SystemExit(f"unknown methods {unknown}; known: {', '.join(METHODS)}")
    if args.report_only:
        from deploy.bench import report_from_disk
        summary = report_from_disk(Path(args.out), scene_files(args.scenes), methods,
                                   {"perception": args.perception, "speed": args.speed, "seed": args.seed,
                                    "jobs": args.jobs, "methods": methods, "scenes": args.scenes,
                                    "wall_time_s": args.report_wall_s})
        res = {"summary": summary, "wall_time_s": args.report_wall_s, "parallel_speedup": None}
    else:
        res = run_bench(cfg, scene_files(args.scenes), methods, args.perception, args.speed, args.seed, args.jobs,
                        Path(args.out), vehicle=args.vehicle)
    for m, v in res["summary"].items():
        print(f"{m}: {v['success']}/{v['total']} success, median min dist {v['median_min_dist_m']} m, "
              f"median length {v['median_traj_length_m']} m")
    print(f"wall {res['wall_time_s']:.0f} s with {args.jobs} jobs (x{res['parallel_speedup']} over the flights one "
          f"after another); report in {Path(args.out) / 'report.md'}")
    return 0


def _latency(args, cfg) -> int:
    from deploy.latency import run
    return run(args, cfg)


def _goto(args, cfg) -> int:
    import zenoh
    from common.bus import client_config
    from common.keys import key
    from common.messages import Goal, Header, encode
    goal = Goal(header=Header(cfg["vehicle"], 0, time.time_ns(), "wgs84"), lat_deg=args.lat, lon_deg=args.lon,
                alt_amsl=args.alt, radius_m=args.radius)
    with zenoh.open(client_config(cfg)) as s:
        s.put(key(cfg["vehicle"], "goal"), encode(goal), congestion_control=zenoh.CongestionControl.BLOCK)
        time.sleep(0.2)
    print(f"goal sent: {args.lat} {args.lon} {args.alt} m AMSL, radius {args.radius} m")
    return 0


def _request(args, cfg) -> int:
    """engage / release: what an operator sends vehicle_io on a real vehicle; waits for its answer."""
    import zenoh
    from common.bus import client_config
    from deploy.launcher import request_vehicle
    with zenoh.open(client_config(cfg)) as s:
        try:
            st = request_vehicle(s, cfg["vehicle"], args.cmd, args.timeout)
        except RuntimeError as e:
            print(f"{args.cmd}: {e}", file=sys.stderr)
            return 1
    done = st.engaged if args.cmd == "engage" else (not st.engaged or st.link == "sim")  # the sim needs no engage
    if not done or st.error:
        print(f"{args.cmd} failed: {st.error or 'the autopilot did not follow'}", file=sys.stderr)
        return 1
    print(f"{args.cmd}: {st.autopilot_mode or 'sim'}, {'armed' if st.armed else 'disarmed'}, link {st.link}")
    return 0


def _terminate(*_):
    raise SystemExit(143)  # unwinds through the Stack context manager, which stops every child


def main(argv=None) -> int:
    signal.signal(signal.SIGTERM, _terminate)
    ap = argparse.ArgumentParser(prog="skyservo", description="Monocular obstacle avoidance among high-rises "
                                 "(flow-synthesis visual servoing) over Zenoh.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="start the stack, fly one scene, write results, stop everything")
    d.add_argument("--scene", default=str(DEFAULT_SCENE))
    d.add_argument("--out", default="out/demo")
    d.add_argument("--timeout", type=float, default=900.0, help="wall-clock limit for the flight [s]")
    s = sub.add_parser("stack", help="start router and services and keep them running")
    s.add_argument("--scene", default=str(DEFAULT_SCENE))
    s.add_argument("--out", default="out/stack")
    s.add_argument("--port", type=int, default=None, help="router port (default: a free one)")
    s.add_argument("--fly", action="store_true", help="publish the scene goal, fly once, exit")
    m = sub.add_parser("sim", help="run only the simulator, in real time, as a PX4 vehicle on a MAVLink link "
                       "(camera on Zenoh); starts its own router unless --router is given")
    m.add_argument("--scene", default=str(DEFAULT_SCENE))
    m.add_argument("--mavlink", default="udpout:127.0.0.1:14540", metavar="URL",
                   help="the link: udpout:HOST:PORT (send to a peer listening there, e.g. MAVSDK's udpin://), "
                   "udpin:HOST:PORT, tcp:, tcpin: or a serial device (default: %(default)s)")
    m.add_argument("--out", default="out/sim")
    r = sub.add_parser("router", help="run only the Zenoh router")
    r.add_argument("--listen", default="tcp/127.0.0.1:7447")
    g = sub.add_parser("goto", help="publish a GPS goal by hand")
    g.add_argument("--lat", type=float, required=True)
    g.add_argument("--lon", type=float, required=True)
    g.add_argument("--alt", type=float, required=True, help="metres above mean sea level")
    g.add_argument("--radius", type=float, default=3.0)
    b = sub.add_parser("bench", help="fly every scene with every method; results.json, report.md, plots/")
    b.add_argument("--scenes", nargs="+", required=True, help="scene files or folders of them")
    b.add_argument("--methods", default="fsvs,flow_balance,radial_flow_balance",
                   help="comma-separated: fsvs, flow_balance, radial_flow_balance, depth_reactive")
    b.add_argument("--perception", default="oracle", choices=["oracle", "learned"],
                   help="mask backend: the oracle BoC rule on sim truth, or the trained network (perception.model_path)")
    b.add_argument("--speed", type=float, default=2.0, help="cruise speed [m/s]")
    b.add_argument("--seed", type=int, default=0)
    # measured on 2 cores, 6 scenes, lockstep, learned: 2 jobs 222 s, 3 jobs 206 s, 4 jobs 207 s (flights wait on each
    # other within a stack, so a third stack fills the idle CPU; a fourth adds nothing)
    b.add_argument("--jobs", type=int, default=3, help="stacks flying in parallel (default: %(default)s)")
    b.add_argument("--out", default="out/bench")
    b.add_argument("--report-only", action="store_true", help="rebuild results.json, report.md and plots from the "
                   "runs already in --out (e.g. after an interrupted bench), flying nothing")
    b.add_argument("--report-wall-s", type=float, default=0.0, help="with --report-only: the wall time to report")
    lat = sub.add_parser("latency", help="fly one scene in real time and time every frame camera -> flow -> mask -> "
                         "command -> setpoint -> applied; latency.json, latency.png")
    lat.add_argument("--scene", required=True)
    lat.add_argument("--rate", type=float, default=20.0, help="camera rate [Hz] (timing.frame_period_s = 1/HZ)")
    lat.add_argument("--duration", type=float, default=None,
                     help="stop after this many seconds of flight (default: when the episode ends)")
    lat.add_argument("--perception", default="learned", choices=["learned", "oracle"])
    lat.add_argument("--load", type=int, default=0, help="competing CPU-bound busy processes during the flight")
    lat.add_argument("--out", default="out/latency")
    lat.add_argument("--compare", metavar="A.json", help="an earlier latency.json to print this run against")
    e = [sub.add_parser(a, help=h) for a, h in (("engage", "ask vehicle_io to take control of the autopilot "
                                                 "(PX4: OFFBOARD + arm; ArduPilot: GUIDED + arm + take-off)"),
                                                ("release", "ask vehicle_io to stop commanding (autopilot holds)"))]
    for p in e:
        p.add_argument("--timeout", type=float, default=30.0)
    for p in (d, s, b):
        p.add_argument("--vehicle", default="sim", choices=["sim", "mavlink"],
                       help="sim: setpoints to the sim over Zenoh; mavlink: vehicle_io flies the sim's PX4 "
                       "endpoint over MAVLink (real time)")
    for p in (d, s, m, g, b, lat, *e):
        config.add_arguments(p)  # sim: --router = an existing router (else it starts its own)
    from deploy.saliency_cli import add_parser as add_saliency_parser
    from deploy.scenes_cli import add_parser as add_scenes_parser
    add_scenes_parser(sub)
    add_saliency_parser(sub)
    args = ap.parse_args(argv)
    if args.cmd == "scenes":
        from deploy.scenes_cli import run as scenes_run
        return scenes_run(args)
    if args.cmd == "saliency":
        from deploy.saliency_cli import run as saliency_run
        return saliency_run(args)
    if args.cmd == "router":
        from deploy.router import main as router_main
        router_main(["--listen", args.listen])
        return 0
    cfg = config.from_args(args)
    return {"demo": _demo, "stack": _stack, "sim": _sim, "goto": _goto, "bench": _bench, "latency": _latency,
            "engage": _request, "release": _request}[args.cmd](args, cfg)


if __name__ == "__main__":
    sys.exit(main())
