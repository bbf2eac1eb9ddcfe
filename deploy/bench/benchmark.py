"""`skyservo bench`: every (scene, method) pair flown through the whole stack, judged, tabled, plotted.

The method is a setting of the control service (control.policy.method), so every method runs the
same services, sensors and vehicle. Each job starts one stack (own router port and vehicle id, so
`--jobs N` stacks fly side by side without cross-talk) and resets it between runs: new scene,
output folder and method in the running processes, replaying exactly like a fresh start. Every
sim is started with the bench's --out and told only a run name, <method>/<scene>, under it.
"""
from __future__ import annotations

import json
import os
import queue
import re
import signal
import statistics
import sys
import threading
import time
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from pathlib import Path

from tqdm import tqdm

from common.service import set_from_signal
from common.settings.worlds import world_name
from deploy.bench.latency import start_load, stop_load
from deploy.report import FrameRecorder, draw_scene, filmstrip_frame, read_trajectory
from deploy.stack.launcher import Stack, with_vehicle
from deploy.stack.speed import with_speed
from services.control.laws import METHODS
from sim_bridge.episode import run_problem
from sim_bridge.families import FAMILIES
from sim_bridge.scene import load_scene

RUN_KEYS = ("scene", "method", "success", "reached_goal", "collided", "timeout", "min_dist_m", "traj_length_m",
            "ground_speed_median_mps", "ground_speed_p90_mps", "ground_speed_max_mps",
            "sim_time_s", "wall_time_s", "steps")
WIND_KEYS = ("headwind_mps", "crosswind_mps")  # from result.json's world: what a run that missed flew against


def run_row(result: dict, scene: str, method: str) -> dict:
    """A run's line in results.json: RUN_KEYS and the wind's head- and crosswind parts."""
    world = result.get("world") or {}
    return {k: result.get(k) for k in RUN_KEYS} | {k: world.get(k) for k in WIND_KEYS} | {"scene": scene,
                                                                                          "method": method}
# in the order of METHODS; a method past the palette, or no longer among them, is drawn black
COLOURS = dict(zip(METHODS, ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:red", "tab:brown"),
                   strict=False))


# A busy process ends itself after this long, so a bench killed outright (SIGKILL) leaves its load behind for
# minutes, not for the hours a family bench flies; the bench replaces the ones that end while it runs.
HOG_S = 300.0


class Load:
    """`n` CPU-bound busy processes for as long as the bench flies (deploy/bench/latency.py's hogs)."""

    def __init__(self, n: int, seconds: float = HOG_S):
        self.seconds = seconds
        self.hogs = start_load(n, seconds)
        self.started = n

    def renew(self) -> None:
        """Replace every hog that has ended by itself."""
        for i, p in enumerate(self.hogs):
            if p.poll() is not None:
                p.wait()
                self.hogs[i] = start_load(1, self.seconds)[0]
                self.started += 1

    def stop(self) -> None:
        stop_load(self.hogs)


def run_config(base: dict, method: str, perception: str, speed: float, seed: int, run_id: int) -> dict:
    cfg = with_speed(base, speed)  # and the limits that must follow it, or a SpeedError naming one
    cfg["vehicle"] = f"bench{run_id}"
    cfg["control"]["policy"].update(method=method)
    cfg["perception"]["mask_backend"] = perception
    cfg["sim"]["seed"] = seed
    return cfg


class Abandoned(Exception):
    """The bench was told to stop (SIGINT / SIGTERM): the run under way is given up, not judged."""


class _Guarded:
    """A stack's Zenoh session that refuses new queries once the bench stops, so a stack waiting for
    liveliness tokens or for its services' resets gives up within a second instead of its timeout."""

    def __init__(self, session, stop: threading.Event):
        self._session, self._stop = session, stop

    def _check(self) -> None:
        if self._stop.is_set():
            raise Abandoned("bench stopping")

    def get(self, *a, **kw):
        self._check()
        return self._session.get(*a, **kw)

    def liveliness(self):
        self._check()
        return self._session.liveliness()

    def __getattr__(self, name):
        return getattr(self._session, name)


class BenchStack(Stack):
    """A Stack that starts no new process and no new query once `stop` is set; stop() still stops all."""

    def __init__(self, *a, stop: threading.Event, **kw):
        self._stop_event = stop
        self._guarded = None
        super().__init__(*a, **kw)

    @property
    def session(self):
        return self._guarded

    @session.setter
    def session(self, s) -> None:
        self._guarded = None if s is None else _Guarded(s, self._stop_event)

    def _spawn(self, *a, **kw):
        if self._stop_event.is_set():  # neither a first start nor a supervisor's restart
            raise Abandoned("bench stopping")
        return super()._spawn(*a, **kw)

    def kill_all(self) -> None:
        """SIGKILL every child now (a second signal: do not wait for anyone); stop() then reaps them."""
        for p in list(self.procs.values()):
            if p.poll() is None:
                p.kill()


def fly_one(stack: Stack, scene_path: Path, keep_frames: bool, stop: threading.Event | None = None
            ) -> tuple[dict, list]:
    """One episode on a stack that has been reset to this scene; raises Abandoned once `stop` is set."""
    rec = FrameRecorder(stack.session, stack.cfg["vehicle"], every=5, keep_pairs=5) if keep_frames else None

    def observer() -> None:
        if stop is not None and stop.is_set():
            raise Abandoned("bench stopping")
        if rec:
            rec.poll()

    try:
        result = stack.fly(load_scene(scene_path), on_done_timeout_s=1800, observer=observer)
    finally:
        if rec:
            rec.poll()
            rec.close()
    return result, (rec.pairs if rec else [])


def summarise(runs: list[dict], methods: list[str]) -> dict:
    out = {}
    for m in methods:
        mine = [r for r in runs if r["method"] == m]
        ok = [r for r in mine if r["success"]]
        dists = [r["min_dist_m"] for r in ok if r["min_dist_m"] is not None]
        out[m] = {"success": len(ok), "total": len(mine),
                  "success_rate": round(len(ok) / len(mine), 4) if mine else 0.0,
                  "median_min_dist_m": round(statistics.median(dists), 3) if dists else None,
                  "median_traj_length_m": round(statistics.median(r["traj_length_m"] for r in ok), 2) if ok else None}
    return out


SUITES = ("campus", "urban")  # scene-name prefixes of the public suite, like the paper's two benchmarks


def suite_of(scene_name: str) -> str:
    """campus / urban (the public suite), a generated family's name (<family>_<seed>_<k>),
    generated (gen_<seed>_<k>), else other."""
    prefix = scene_name.split("_")[0]
    if prefix in SUITES:
        return prefix
    family = re.fullmatch(r"(.+)_\d+_\d+", scene_name)
    if family and family[1] in FAMILIES:
        return family[1]
    return "generated" if family and family[1] == "gen" else "other"


def interrupted_md(intr: dict) -> list[str]:
    """The report's note on a bench stopped by a signal: what is missing and why."""
    def names(rs):
        return ", ".join(f"{r['scene']}/{r['method']}" for r in rs) or "none"
    missing = len(intr["abandoned"]) + len(intr["not_started"])
    return [f"**Interrupted by {intr['signal']}**: {intr['finished']} of {intr['planned']} runs finished, "
            f"{missing} missing (abandoned in flight, not judged: {names(intr['abandoned'])}; "
            f"not started: {names(intr['not_started'])}). The tables below hold the finished runs only.", ""]


def report_md(runs: list[dict], methods: list[str], summary: dict, cfg: dict, interrupted: dict | None = None) -> str:
    left = {r["scene"] for r in interrupted["abandoned"] + interrupted["not_started"]} if interrupted else set()
    scenes = sorted({r["scene"] for r in runs} | left)
    suites = sorted({suite_of(s) for s in scenes})
    by = {(r["scene"], r["method"]): r for r in runs}
    load = f", {cfg['load']} busy processes beside it" if cfg.get("load") else ""
    cores = f" on {cfg['cpus']:g} cores" if cfg.get("cpus") else ""
    vehicle = f"vehicle `{cfg.get('vehicle', 'sim')}` ({cfg.get('timing', 'lockstep')}{cores}{load}), "
    lines = ["# Benchmark", "", *(interrupted_md(interrupted) if interrupted else []),
             f"Perception `{cfg['perception']}`, {vehicle}cruise {cfg['speed']} m/s, seed {cfg['seed']}, "
             f"{len(scenes)} scenes x {len(methods)} methods, wall {cfg['wall_time_s']:.0f} s with {cfg['jobs']} jobs "
             f"(flights alone would take {cfg['flight_wall_time_sum_s']:.0f} s one after another: "
             f"x{cfg['parallel_speedup']}).",
             "", "## Success rate", "", "| method | " + " | ".join(suites) + " | total |",
             "|---|" + "---|" * (len(suites) + 1)]
    for m in methods:
        cells = []
        for su in suites + [None]:
            mine = [by[(s, m)] for s in scenes if (s, m) in by and (su is None or suite_of(s) == su)]
            ok = sum(r["success"] for r in mine)
            cells.append(f"{ok}/{len(mine)} ({100 * ok / max(len(mine), 1):.1f} %)")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    lines += ["", "## Per scene: min distance to any building [m] / trajectory length [m] (x = failed)", "",
              "| scene | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for s in scenes:
        cells = []
        for m in methods:
            r = by.get((s, m))
            if r is None and interrupted and any((a["scene"], a["method"]) == (s, m) for a in interrupted["abandoned"]):
                cells.append("abandoned")
            elif r is None:
                cells.append("not run")
            elif not r["success"]:
                cells.append("x (collision)" if r["collided"] else "x")
            else:
                md = "-" if r["min_dist_m"] is None else f"{r['min_dist_m']:.1f}"
                cells.append(f"{md} / {r['traj_length_m']:.0f}")
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    lines += ["", "## Summary", "", "| method | success | median min dist [m] | median length [m] |",
              "|---|---|---|---|"]
    for m in methods:
        v = summary[m]
        lines.append(f"| {m} | {v['success']}/{v['total']} | {v['median_min_dist_m']} | {v['median_traj_length_m']} |")
    return "\n".join(lines) + "\n"


def plot_scene(scene, trajs: dict, runs: dict, frames: list, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    fig = plt.figure(figsize=(12, 8 if frames else 6))
    ax = fig.add_axes([0.06, 0.36, 0.9, 0.6] if frames else [0.08, 0.1, 0.88, 0.85])
    draw_scene(ax, scene)
    for m, t in trajs.items():
        r = runs[m]
        tag = "ok" if r["success"] else ("collision" if r["collided"] else "timeout")
        ax.plot(t[:, 1], t[:, 2], color=COLOURS.get(m, "k"), lw=1.5, label=f"{m} ({tag})")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(scene.name)
    if frames:
        pick = [frames[int(i)] for i in np.linspace(0, len(frames) - 1, min(5, len(frames)))]
        for k, (seq, rgb, mask) in enumerate(pick):
            a = fig.add_axes([0.02 + k * 0.196, 0.02, 0.19, 0.3])
            a.imshow(filmstrip_frame(rgb, mask, seq)[:, : rgb.shape[1]])
            a.axis("off")
    fig.savefig(path, dpi=80)
    plt.close(fig)


def write_outputs(out: Path, scenes: list[Path], methods: list[str], runs: list[dict], frames: dict,
                  cfg: dict, interrupted: dict | None = None) -> dict:
    """results.json, report.md and plots/ from the runs; returns the summary. `interrupted` (a bench
    stopped by a signal) adds its own key to results.json and a note on top of report.md."""
    names = {p: load_scene(p).name for p in scenes}
    runs.sort(key=lambda r: (r["scene"], methods.index(r["method"])))
    summary = summarise(runs, methods)
    serial = sum(r["wall_time_s"] or 0.0 for r in runs)  # flight wall time as if run one after another
    wall = cfg.get("wall_time_s")
    cfg.update(flight_wall_time_sum_s=round(serial, 1), parallel_speedup=round(serial / wall, 2) if wall else None)
    doc = {"runs": runs, "summary": summary, "config": cfg} | ({"interrupted": interrupted} if interrupted else {})
    (out / "results.json").write_text(json.dumps(doc, indent=2))
    (out / "report.md").write_text(report_md(runs, methods, summary, cfg, interrupted))
    (out / "plots").mkdir(exist_ok=True)
    for p in scenes:
        n = names[p]
        here = {r["method"]: r for r in runs if r["scene"] == n}
        if interrupted and not here:
            continue  # a stopping bench draws only what it flew
        trajs = {m: read_trajectory(out / m / n / "trajectory.csv") for m in methods if m in here}
        plot_scene(load_scene(p), trajs, here, frames.get(n, []), out / "plots" / f"{n}.png")
    return summary


def report_from_disk(out: Path, scenes: list[Path], methods: list[str], cfg: dict) -> dict:
    """Rebuild the outputs from the per-run result.json files already in `out` (no filmstrips)."""
    runs = []
    for p in scenes:
        n = load_scene(p).name
        for m in methods:
            f = out / m / n / "result.json"
            if f.exists():
                r = json.loads(f.read_text())
                runs.append(run_row(r, n, m))
    return write_outputs(out, scenes, methods, runs, {}, cfg)


SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


def run_bench(base_cfg: dict, scenes: list[Path], methods: list[str], perception: str, speed: float, seed: int,
              jobs: int, out: Path, vehicle: str = "sim", load: int = 0) -> dict:
    """Fly every (scene, method) pair on `jobs` stacks, beside `load` busy processes (class Load).

    SIGINT / SIGTERM (when called from the main thread): the workers abandon the flight under way
    (marked abandoned, not a failure), start nothing new and stop their stacks; results.json,
    report.md and plots/ are written for the runs that finished, marked interrupted, and the bench
    raises SystemExit(130 / 143), leaving both signals ignored to the exit. A second signal SIGKILLs every
    child at once."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "plots").mkdir(exist_ok=True)
    names = {p: load_scene(p).name for p in scenes}
    if len(set(names.values())) != len(names):
        raise ValueError("scene names must be unique across the suite")
    for n in names.values():  # before any flight: the sim would refuse the run name <method>/<scene>
        if "/" in n or run_problem(n):
            raise ValueError(f"scene name {n!r} cannot name a run folder: use letters, digits and _ . - only")
    tasks = [(p, m) for p in scenes for m in methods]
    timing = "realtime" if vehicle == "mavlink" else base_cfg["timing"]["mode"]
    if timing == "realtime" and min(jobs, len(tasks)) > 1:
        print(f"bench: {jobs} stacks flying side by side in real time load each other: their latency is part "
              "of the result", file=sys.stderr, flush=True)
    runs, frames, abandoned, lock = [], {}, [], threading.Lock()
    stop, stacks, signals = threading.Event(), [], []

    def say(msg: str) -> None:
        try:
            print(msg, file=sys.stderr, flush=True)
        except RuntimeError:  # reentrant: the signal came in the middle of another write to stderr
            pass

    def on_signal(signum, _frame) -> None:
        signals.append(signum)
        if len(signals) == 1:
            set_from_signal(stop)
            say(f"\nbench: {signal.Signals(signum).name}, stopping "
                "(abandoning flights under way; again to kill at once)")
        else:
            for st in list(stacks):  # noqa: PERF101  (a copy: the bench's threads change it meanwhile)
                st.kill_all()
            say("bench: killed every child")

    previous = {}
    hogs: Load | None = None
    if threading.current_thread() is threading.main_thread():
        for sig in SIGNAL_EXIT:
            previous[sig] = signal.signal(sig, on_signal)
    try:
        t0 = time.monotonic()
        bar = tqdm(total=len(tasks), unit="run", desc="bench")

        todo: queue.Queue = queue.Queue()
        for t in tasks:
            todo.put(t)

        def stopping() -> bool:
            """After a failure: is the bench stopping? A Ctrl-C reaches the children too (one process group),
            so a child may die of it a moment before our handler has run: give the signal a second to land."""
            return stop.wait(1.0)

        def worker(j: int) -> None:
            """One stack per job, started once; every run is a reset of it (scene, output folder, method)."""
            if stop.is_set():
                return
            first_method = tasks[0][1]
            stack = BenchStack(with_vehicle(run_config(base_cfg, first_method, perception, speed, seed, j), vehicle),
                               scenes[0], out / "_stacks" / f"job{j}", sim_out=out, stop=stop)
            stacks.append(stack)
            try:
                stack.start()
            except Exception:
                if stopping():
                    return  # start() has stopped whatever it had started
                raise
            try:
                while not stop.is_set():
                    try:
                        p, m = todo.get_nowait()
                    except queue.Empty:
                        return
                    try:
                        stack.reset(p, f"{m}/{names[p]}", policy={"method": m, "cruise_speed": speed})
                    except Exception:
                        if stopping():
                            return  # stopped before this run flew: it counts as not started
                        raise
                    try:
                        result, pairs = fly_one(stack, p, keep_frames=(m == "fsvs"), stop=stop)
                    except Exception:
                        if not stopping():
                            raise
                        with lock:  # Abandoned, or a child that died of the same Ctrl-C before we noticed
                            abandoned.append({"scene": names[p], "method": m})
                        return
                    with lock:
                        runs.append(run_row(result, names[p], m))
                        if pairs:
                            frames[names[p]] = pairs
                        bar.update(1)
                        bar.set_postfix_str(f"success {sum(r['success'] for r in runs)}/{len(runs)}")
            finally:
                stack.stop()

        load_average = [round(v, 2) for v in os.getloadavg()]  # before our own load: how quiet "quiet" was
        hogs = Load(load)
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(worker, j) for j in range(min(jobs, len(tasks)))]
            while True:  # a short wait, not f.result(): the signal handler runs between waits
                hogs.renew()
                done, pending = wait(futures, timeout=0.5, return_when=FIRST_EXCEPTION)
                if not pending or any(f.exception() for f in done):
                    break
            for f in futures:
                if f.done():
                    f.result()  # a worker's error (not a stop): raised once the others have finished
        hogs.stop()
        bar.close()
        wall = time.monotonic() - t0
        cfg = {"perception": perception, "speed": speed, "seed": seed, "jobs": jobs, "methods": methods,
               "vehicle": vehicle, "timing": timing, "world": world_name(base_cfg),
               "load": load, "load_average_at_start": load_average,
               "scenes": [str(p) for p in scenes], "wall_time_s": round(wall, 1),
               "cpus": base_cfg["scheduling"]["cpus"] or None}
        intr = None
        if signals:
            seen = {(r["scene"], r["method"]) for r in runs} | {(a["scene"], a["method"]) for a in abandoned}
            intr = {"signal": signal.Signals(signals[0]).name, "planned": len(tasks), "finished": len(runs),
                    "abandoned": abandoned, "not_started": [{"scene": names[p], "method": m} for p, m in tasks
                                                            if (names[p], m) not in seen]}
        summary = write_outputs(out, scenes, methods, runs, frames, cfg, intr)
    finally:
        if hogs is not None:
            hogs.stop()
        for sig, h in previous.items():
            # Once stopping, further signals are ignored to the exit: Python puts SIG_DFL back while it shuts
            # down, and a late Ctrl-C would turn exit 130 into a death by SIGINT
            signal.signal(sig, signal.SIG_IGN if signals else h)
    if signals:  # a signal during the last writes still ends the process with its code
        name = signal.Signals(signals[0]).name
        print(f"bench interrupted by {name}: {len(runs)}/{len(tasks)} runs finished, {len(abandoned)} abandoned, "
              f"{len(intr['not_started']) if intr else 0} not started; report in {out / 'report.md'}",
              file=sys.stderr, flush=True)
        raise SystemExit(SIGNAL_EXIT[signals[0]])
    return {"summary": summary, "wall_time_s": wall, "parallel_speedup": cfg["parallel_speedup"]}
