"""`skyservo latency`: one real-time flight through the whole stack, timed frame by frame.

The launcher asks the services for their traces once, at the end, and joins them by frame seq
(deploy/bench/stages.py: camera -> flow -> mask -> command -> setpoint -> applied); beside them the
CPU and peak RSS of every process and the speed held. Writes latency.json and latency.png into --out.
`python -m deploy.bench.latency` takes the same options.
"""
from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from deploy.args import (
    CPUS_HELP,
    SCENE_HELP,
    SECURE_HELP,
    Parser,
    StartupFailed,
    UsageError,
    check_cpus,
    finite,
    out_dir,
    positive,
)
from deploy.bench import harness, latency_report
from deploy.bench.stages import analyze

SPEED_DT_S = 0.1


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


def parser(ap: Parser | None = None) -> Parser:
    """The options of `skyservo latency` (deploy/cli/bench.py adds them to its subcommand)."""
    ap = ap or harness.parser("skyservo latency", __doc__)
    ap.add_argument("--scene", required=True, help=SCENE_HELP)
    ap.add_argument("--secure", metavar="DIR", help=SECURE_HELP)
    ap.add_argument("--rate", type=positive, help="camera rate [Hz] (timing.frame_period_s = 1/HZ)")
    ap.add_argument("--perception", choices=["learned", "oracle"],
                    help="mask backend: the trained network, or the oracle BoC rule on sim truth")
    ap.add_argument("--load", type=int, help="competing CPU-bound busy processes during the flight")
    ap.add_argument("--cpus", type=finite, help=CPUS_HELP)
    ap.add_argument("--compare", metavar="A.json", help="an earlier latency.json to print this run against")
    ap.add_argument("--record", metavar="FILE.mcap", help="record the flight meanwhile (what recording costs: "
                    "python -m deploy.studies.recording_cost)")
    return harness.add_options(ap, run, duration="stop after this many seconds of flight (default: when the "
                               "episode ends)")


@contextlib.contextmanager
def started(stack):
    """A started Stack, stopped on exit; one that does not come up (a service that refused its settings,
    say) is one line."""
    try:
        stack.start()
    except (RuntimeError, TimeoutError, OSError) as e:
        raise StartupFailed(str(e)) from None
    try:
        yield stack
    finally:
        stack.stop()


def run(*, scene: str, rate: float = 20.0, duration: float | None = None, perception: str = "learned",
        load: int = 0, cpus: float | None = None, compare: str | None = None, record: str | None = None,
        secure: str | None = None, out: str = "out/latency", seed: int = 0,
        config: harness.ConfigOptions = harness.REALTIME) -> dict:
    """One timed flight; latency.json's content (also printed as a table, against --compare's)."""
    command = harness.command(parser(), locals())
    from deploy.recording.recorder import recording
    from deploy.report import SimProgress
    from deploy.stack.launcher import Stack
    from sim_bridge.scene import load_scene
    if rate <= 0:
        raise UsageError(f"--rate {rate:g}: expected a positive rate")
    if load < 0:
        raise UsageError(f"--load {load}: expected 0 or more busy processes")
    try:
        other = json.loads(Path(compare).read_text()) if compare else None
    except OSError as e:
        raise UsageError(f"--compare {compare}: cannot read it ({e.strerror or e})") from None
    except ValueError as e:
        raise UsageError(f"--compare {compare}: not a latency.json ({e})") from None
    scene_file = load_scene(scene)  # fail before starting anything on a bad file
    cfg = config.load(timing="realtime", seed=seed)
    cfg["timing"]["frame_period_s"] = 1.0 / rate
    cfg["perception"]["mask_backend"] = perception
    if secure:
        cfg["zenoh"]["secrets"] = secure
    if cpus is not None:
        cfg["scheduling"]["cpus"] = check_cpus(cpus)
    out = out_dir(out)
    for name in ("trajectory.csv", "result.json"):  # a cut flight writes neither: never read an older run's
        (out / name).unlink(missing_ok=True)
    limit = scene_file.time_limit_s if duration is None else min(duration, scene_file.time_limit_s)
    rep = {"command": command, "load_average": [round(v, 2) for v in os.getloadavg()],
           "rate_hz": rate, "load": load, "perception": perception, "scene": scene_file.name,
           "scheduling": cfg["scheduling"]}
    hogs: list[subprocess.Popen] = []
    try:
        with started(Stack(cfg, scene, out)) as stack, recording(cfg, record, stack.session) as rec:
            hogs = start_load(load, limit + 120.0)
            rep["load_pids"] = [p.pid for p in hogs]
            procs = {n: p.pid for n, p in stack.procs.items()}
            procs.update({f"{n}.child{i}": c for n, pid in list(procs.items()) for i, c in enumerate(children(pid))})
            procs.update({f"hog{i}": p.pid for i, p in enumerate(hogs)})
            gps = GpsSpeeds(stack.session, cfg["vehicle"])
            with SimProgress(stack.session, cfg["vehicle"], limit, "realtime") as bar:
                def observe():
                    gps.poll()
                    bar.poll()
                stack.begin(scene_file)
                t0, cpu0 = time.monotonic(), {n: cpu_seconds(pid) for n, pid in procs.items()}
                # an episode that outlasts its own time limit by this much is stuck, not slow
                wait_s = duration if duration is not None and duration < scene_file.time_limit_s \
                    else scene_file.time_limit_s + 30.0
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
    harness.write(out, "latency", rep, latency_report.plot)
    print(latency_report.table(rep))
    if other is not None:
        print(latency_report.compare(rep, other, compare))
    return rep


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
