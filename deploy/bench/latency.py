"""`skyservo latency`: one real-time flight through the whole stack, timed frame by frame.

Every service traces when a frame passed it (common.log.Counters.trace, wall-clock ns); the
launcher asks for those traces once, at the end, and joins them by frame seq:
camera -> flow -> mask -> command -> setpoint -> applied.
"""
from __future__ import annotations

import copy
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CHAIN = ("camera", "flow", "mask", "command", "setpoint", "applied")
INCREMENTS = ("perception", "control", "vehicle_io", "sim_apply")
STAGES = CHAIN[1:] + INCREMENTS
SPEED_DT_S = 0.1
FRAME_DROPS = {"sim_bridge": ("camera_late",), "perception": ("dropped.image",),
               "control": ("dropped.frames", "unpaired.mask", "unpaired.flow"), "vehicle_io": ("superseded",),
               "router": ()}


def first_events(stats: dict) -> dict[str, dict[int, int]]:
    """{stage: {seq: t_ns}} from Stack.stats(trace=True). The earliest event per frame wins: the
    sim flies a setpoint for several frames and vehicle_io may send one twice, but the latency is
    when it first got there."""
    ev: dict[str, dict[int, int]] = {s: {} for s in CHAIN}
    for svc in stats.values():
        for stage, rows in (svc.get("trace") or {}).items():
            d = ev.setdefault(stage, {})
            for seq, t in rows:
                if seq not in d or t < d[seq]:
                    d[seq] = int(t)
    return ev


def frames(ev: dict[str, dict[int, int]]) -> dict[int, dict[str, int]]:
    """Per camera frame, the stages it passed in chain order, up to the first one it missed: a
    setpoint for a frame whose command nobody traced is not that frame's answer."""
    out = {}
    for seq in sorted(ev["camera"]):
        f = {"camera": ev["camera"][seq]}
        for stage in CHAIN[1:]:
            t = ev.get(stage, {}).get(seq)
            if t is None:
                break
            f[stage] = t
        out[seq] = f
    return out


def latencies_ms(fr: dict[int, dict[str, int]]) -> dict[str, list[float]]:
    """Cumulative stages (event - camera stamp), the four increments and end_to_end, per frame."""
    out: dict[str, list[float]] = {k: [] for k in STAGES + ("end_to_end",)}
    for f in fr.values():
        cam = f["camera"]
        for s in CHAIN[1:]:
            if s in f:
                out[s].append((f[s] - cam) / 1e6)
        if "mask" not in f:
            continue
        perceived = max(f["flow"], f["mask"])  # control needs both
        out["perception"].append((perceived - cam) / 1e6)
        prev = perceived
        for name, stage in (("control", "command"), ("vehicle_io", "setpoint"), ("sim_apply", "applied")):
            if stage not in f:
                break
            out[name].append((f[stage] - prev) / 1e6)
            prev = f[stage]
        if "applied" in f:
            out["end_to_end"].append((f["applied"] - cam) / 1e6)
    return out


def summary(ms: list[float]) -> dict:
    if not ms:
        return {"p50_ms": None, "p95_ms": None, "p99_ms": None, "max_ms": None, "n": 0}
    p50, p95, p99 = (round(float(v), 3) for v in np.percentile(ms, [50, 95, 99]))
    return {"p50_ms": p50, "p95_ms": p95, "p99_ms": p99, "max_ms": round(float(max(ms)), 3), "n": len(ms)}


def dropped(fr: dict[int, dict[str, int]]) -> dict[str, int]:
    """Frames that reached the previous stage but not this one. Only frames older than the newest
    one through the stage count: those still in flight when the trace was read are not lost."""
    out = {}
    for prev, stage in zip(CHAIN, CHAIN[1:], strict=False):
        last = max((s for s, f in fr.items() if stage in f), default=-1)
        out[stage] = sum(1 for s, f in fr.items() if prev in f and stage not in f and s < last)
    return out


def analyze(stats: dict) -> dict:
    ev = first_events(stats)
    fr = frames(ev)
    lat = latencies_ms(fr)
    drops = dropped(fr)
    counters = {f"{svc}.{k}": v for svc, d in sorted(stats.items()) for k, v in d.get("counters", {}).items()
                if k.startswith("dropped.") or k in FRAME_DROPS.get(svc, ())}
    # frames the services let go themselves; a sensor inbox keeping only its newest fix is by design
    drops["counters"] = sum(v for k, v in counters.items()
                            if k.split(".", 1)[1] in FRAME_DROPS.get(k.split(".")[0], ()))
    return {"end_to_end": summary(lat["end_to_end"]), "stages": {s: summary(lat[s]) for s in STAGES},
            "dropped": drops, "dropped_counters": counters,
            "trace_events": {s: len(ev.get(s, {})) for s in CHAIN},
            "end_to_end_samples_ms": [round(v, 2) for v in lat["end_to_end"]]}


def held_speed(traj_csv: Path, gps_speeds: list[float]) -> dict:
    """Median and p10 of the horizontal speed: from the sim's trajectory (one row per physics step),
    or, when the flight was cut and the sim wrote none, from the GPS velocities seen on the way."""
    if traj_csv.exists():
        t = np.loadtxt(traj_csv, delimiter=",", skiprows=1, ndmin=2)
        # resampled at 0.1 s: real-time physics steps can be a millisecond, shorter than the file's
        # 0.1 mm rounding can resolve as a speed
        grid = np.arange(t[0, 0], t[-1, 0], SPEED_DT_S) if len(t) > 1 else np.zeros(0)
        xy = [np.interp(grid, t[:, 0], t[:, i]) for i in (1, 2)]
        v = np.hypot(np.diff(xy[0]), np.diff(xy[1])) / SPEED_DT_S
        source = "trajectory.csv"
    else:
        v, source = np.asarray(gps_speeds, float), "gps"
    if v.size == 0:
        return {"median_mps": None, "p10_mps": None, "source": source}
    return {"median_mps": round(float(np.median(v)), 3), "p10_mps": round(float(np.percentile(v, 10)), 3),
            "source": source}


def cpu_seconds(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            rest = f.read().rsplit(")", 1)[1].split()  # the command name may hold spaces
    except OSError:
        return None
    return (int(rest[11]) + int(rest[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def children(pid: int) -> list[int]:
    """Live child processes of pid (the sim's render process is one)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, ValueError, IndexError):
                continue
    return sorted(out)


def peak_rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return round(int(line.split()[1]) / 1024, 1)
    except OSError:
        pass
    return None


HOG = "import time\nend = time.monotonic() + {s:.1f}\nwhile time.monotonic() < end:\n    pass\n"


def start_load(n: int, seconds: float) -> list[subprocess.Popen]:
    """n busy loops at normal priority; each stops by itself after `seconds`, so none outlives a
    launcher that was killed before it could kill them."""
    return [subprocess.Popen([sys.executable, "-c", HOG.format(s=seconds)], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(n)]


def stop_load(hogs: list[subprocess.Popen]) -> None:
    for p in hogs:
        if p.poll() is None:
            p.kill()
        p.wait()


class GpsSpeeds:
    """Horizontal speeds from sensors/gps while flying (the held speed of a flight cut short)."""

    def __init__(self, session, vehicle: str):
        import zenoh

        from common import keys
        self._sub = session.declare_subscriber(keys.key(vehicle, "gps"), zenoh.handlers.FifoChannel(1024))
        self.speeds: list[float] = []

    def poll(self) -> None:
        from common.messages import DecodeError, GpsFix, decode
        while (s := self._sub.handler.try_recv()) is not None:
            try:
                g = decode(s.payload.to_bytes(), GpsFix)
            except DecodeError:
                continue
            self.speeds.append(float(np.hypot(g.vel_ned[0], g.vel_ned[1])))


def command_line(args) -> str:
    argv = ["skyservo", "latency", "--scene", str(args.scene), "--rate", f"{args.rate:g}", "--perception",
            args.perception, "--load", str(args.load), "--out", str(args.out)]
    argv += ["--duration", f"{args.duration:g}"] if args.duration is not None else []
    argv += ["--compare", args.compare] if args.compare else []
    argv += ["--secure", args.secure] if getattr(args, "secure", None) else []
    argv += ["--record", str(args.record)] if getattr(args, "record", None) else []
    argv += [a for item in args.set for a in ("--set", item)]
    return shlex.join(argv)


def run(args, cfg) -> int:
    from deploy.bench.latency_report import compare, plot, table
    from deploy.recording.recorder import recording
    from deploy.report import SimProgress
    from deploy.stack.launcher import Stack
    from sim_bridge.scene import load_scene
    scene = load_scene(args.scene)  # fail before starting anything on a bad file
    cfg = copy.deepcopy(cfg)
    if args.rate <= 0:
        raise SystemExit(f"--rate must be positive, got {args.rate:g}")
    cfg["timing"].update(mode="realtime", frame_period_s=1.0 / args.rate)
    cfg["perception"]["mask_backend"] = args.perception
    other = json.loads(Path(args.compare).read_text()) if args.compare else None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in ("trajectory.csv", "result.json"):  # a cut flight writes neither: never read an older run's
        (out / name).unlink(missing_ok=True)
    limit = scene.time_limit_s if args.duration is None else min(args.duration, scene.time_limit_s)
    rep = {"command": command_line(args), "load_average": [round(v, 2) for v in os.getloadavg()],
           "rate_hz": args.rate, "load": args.load, "perception": args.perception, "scene": scene.name}
    hogs: list[subprocess.Popen] = []
    try:
        with Stack(cfg, args.scene, out) as stack, recording(cfg, getattr(args, "record", None), stack.session) as rec:
            hogs = start_load(args.load, limit + 120.0)
            rep["load_pids"] = [p.pid for p in hogs]
            procs = {n: p.pid for n, p in stack.procs.items()}
            procs.update({f"{n}.child{i}": c for n, pid in list(procs.items()) for i, c in enumerate(children(pid))})
            procs.update({f"hog{i}": p.pid for i, p in enumerate(hogs)})
            gps = GpsSpeeds(stack.session, cfg["vehicle"])
            with SimProgress(stack.session, cfg["vehicle"], limit, "realtime") as bar:
                def observe():
                    gps.poll()
                    bar.poll()
                stack.begin(scene)
                t0, cpu0 = time.monotonic(), {n: cpu_seconds(pid) for n, pid in procs.items()}
                # an episode that outlasts its own time limit by this much is stuck, not slow
                wait_s = args.duration if args.duration is not None and args.duration < scene.time_limit_s \
                    else scene.time_limit_s + 30.0
                try:
                    result, rep["partial"] = stack.wait_done(wait_s, observe), False
                except TimeoutError:
                    result, rep["partial"] = {"partial": True, "reason": f"stopped after {wait_s:g} s of flight"}, True
            wall = time.monotonic() - t0
            cpu1 = {n: cpu_seconds(pid) for n, pid in procs.items()}
            rss = {n: peak_rss_mb(pid) for n, pid in procs.items() if not n.startswith("hog")}
            stats = stack.stats(5.0, trace=True)
            result["services"] = {n: {k: v for k, v in st.items() if k != "trace"} for n, st in stats.items()}
            if rec is not None:
                rep["recording"] = rec.stop()
                rep["recording"]["mb_per_min"] = round(
                    sum(Path(f).stat().st_size for f in rep["recording"]["files"]) / 1e6 / (wall / 60), 1)
    finally:
        stop_load(hogs)
    cores = {n: None if cpu0[n] is None or cpu1[n] is None else round((cpu1[n] - cpu0[n]) / wall, 3) for n in procs}
    stack_cores = {n: c for n, c in cores.items() if not n.startswith("hog")}
    rep.update(analyze(stats))
    rep["cpu_cores"] = {**stack_cores, "total": round(sum(c or 0.0 for c in stack_cores.values()), 3)}
    rep["load_cpu_cores"] = {n: c for n, c in cores.items() if n.startswith("hog")}
    rep.update(rss_mb=rss, flight_wall_s=round(wall, 2), held_speed=held_speed(out / "trajectory.csv", gps.speeds),
               result=result)
    (out / "latency.json").write_text(json.dumps(rep, indent=2) + "\n")
    plot(rep, out / "latency.png")
    print(table(rep))
    if other is not None:
        print(compare(rep, other, args.compare))
    return 0
