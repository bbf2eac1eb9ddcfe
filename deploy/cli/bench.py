"""`skyservo bench | latency`: the benchmark over scene suites, and one real-time flight timed frame by frame."""
from __future__ import annotations

from pathlib import Path

from common import config
from deploy.args import (
    CPUS_HELP,
    SECURE_HELP,
    VEHICLE_HELP,
    UsageError,
    check_cpus,
    finite,
    out_dir,
    positive,
    positive_int,
)
from deploy.bench import harness, latency
from services.control.laws import METHODS

LOCKSTEP_JOBS = 3  # measured on 2 cores: see --jobs


def _bench(args, cfg) -> int:
    from deploy.bench.benchmark import run_bench
    from sim_bridge.scene import load_scene, scene_files
    methods = [m for m in args.methods.split(",") if m]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown or not methods:
        raise UsageError(f"--methods {args.methods}: unknown {', '.join(unknown) or 'none given'}; known: "
                         f"{', '.join(METHODS)}")
    files = scene_files(args.scenes)
    if not files:
        raise UsageError(f"--scenes {' '.join(args.scenes)}: no scene files (.yaml, .yml, .json) there")
    names: dict = {}
    for f in files:  # every file loads, names unique: before any stack starts
        names.setdefault(load_scene(f).name, []).append(str(f))
    twice = {n: fs for n, fs in names.items() if len(fs) > 1}
    if twice:
        n, fs = next(iter(twice.items()))
        raise UsageError(f"--scenes: scene names must be unique across the suite; {n!r} is the name in {', '.join(fs)}")
    if args.load < 0:
        raise UsageError(f"--load {args.load}: expected 0 or more busy processes")
    realtime = cfg["timing"]["mode"] == "realtime" or args.vehicle == "mavlink"
    jobs = args.jobs or (harness.REALTIME_JOBS if realtime else LOCKSTEP_JOBS)
    if args.cpus is not None:
        if args.cpus and jobs > 1:  # each stack would have those cores: not what one board gets
            raise UsageError(f"--cpus {args.cpus:g} with --jobs {jobs}: the stacks would share those cores; "
                             "give --jobs 1")
        cfg["scheduling"]["cpus"] = check_cpus(args.cpus)
    from deploy.stack.speed import SpeedError, with_speed
    try:
        with_speed(cfg, args.speed)  # refused here, at once, rather than in every job
    except SpeedError as e:
        raise UsageError(f"--speed: {e}") from None
    if args.report_only:
        from deploy.bench.benchmark import report_from_disk
        summary = report_from_disk(Path(args.out), files, methods,
                                   {"perception": args.perception, "speed": args.speed, "seed": args.seed,
                                    "jobs": jobs, "methods": methods, "scenes": args.scenes,
                                    "timing": cfg["timing"]["mode"], "load": args.load,
                                    "wall_time_s": args.report_wall_s})
        res = {"summary": summary, "wall_time_s": args.report_wall_s, "parallel_speedup": None}
    else:
        res = run_bench(cfg, files, methods, args.perception, args.speed, args.seed, jobs,
                        out_dir(args.out), vehicle=args.vehicle, load=args.load)
    for m, v in res["summary"].items():
        print(f"{m}: {v['success']}/{v['total']} success, median min dist {v['median_min_dist_m']} m, "
              f"median length {v['median_traj_length_m']} m")
    print(f"wall {res['wall_time_s']:.0f} s with {jobs} jobs (x{res['parallel_speedup']} over the flights one "
          f"after another); report in {Path(args.out) / 'report.md'}")
    return 0


def _latency(args, _cfg) -> int:
    latency.run(**harness.settings(args, latency.run))  # loads its config from the options itself
    return 0


def add_parsers(sub) -> dict:
    """Register bench and latency; returns each command's function."""
    b = sub.add_parser("bench", help="fly every scene with every method; results.json, report.md, plots/")
    b.add_argument("--scenes", nargs="+", required=True, help="scene files or folders of them")
    b.add_argument("--methods", default="fsvs,flow_balance,radial_flow_balance",
                   help=f"comma-separated, of: {', '.join(METHODS)}")
    b.add_argument("--perception", default="oracle", choices=["oracle", "learned"],
                   help="mask backend: the oracle BoC rule on sim truth, or the trained network "
                        "(perception.model_path)")
    b.add_argument("--speed", type=positive, default=2.0, help="cruise speed [m/s], with the limits that must "
                   "follow it raised from their defaults (refused above one you set) (default: %(default)s)")
    b.add_argument("--seed", type=int, default=0, help="seed of every flight (sensor noise, the CEM)")
    # measured on 2 cores, 6 scenes, lockstep, learned: 2 jobs 222 s, 3 jobs 206 s, 4 jobs 207 s (flights wait on each
    # other within a stack, so a third stack fills the idle CPU; a fourth adds nothing)
    b.add_argument("--jobs", type=positive_int, help=f"stacks flying in parallel (default: {LOCKSTEP_JOBS}, "
                   f"in real time {harness.REALTIME_JOBS})")
    b.add_argument("--load", type=int, default=0, help="CPU-bound busy processes running beside the flights, "
                   "e.g. 2 on a 2-core machine (recorded in results.json) (default: %(default)s)")
    b.add_argument("--out", default="out/bench", help="output folder (created)")
    b.add_argument("--secure", metavar="DIR", help=SECURE_HELP)
    b.add_argument("--report-only", action="store_true", help="rebuild results.json, report.md and plots from the "
                   "runs already in --out (e.g. after an interrupted bench), flying nothing")
    b.add_argument("--report-wall-s", type=finite, default=0.0, help="with --report-only: the wall time to report [s]")
    b.add_argument("--vehicle", default="sim", choices=["sim", "mavlink"], help=VEHICLE_HELP)
    b.add_argument("--cpus", type=finite, help=CPUS_HELP + "; with --jobs 1")
    config.add_arguments(b, router=False)  # it starts its own router on a free port
    latency.parser(sub.add_parser("latency", help="fly one scene in real time and time every frame camera -> flow -> "
                                  "mask -> command -> setpoint -> applied; latency.json, latency.png"))
    return {"bench": _bench, "latency": _latency}
