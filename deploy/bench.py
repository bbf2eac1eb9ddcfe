"""`skyservo bench`: every (scene, method) pair flown through the whole stack, judged, tabled, plotted.

The method is a setting of the control service (control.policy.method), so every method runs the
same services, sensors and vehicle. Each job starts one stack (own router port and vehicle id, so
`--jobs N` stacks fly side by side without cross-talk) and resets it between runs: new scene,
output folder and method in the running processes, replaying exactly like a fresh start.
"""
from __future__ import annotations

import copy
import json
import queue
import statistics
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from tqdm import tqdm

from deploy.launcher import Stack, with_vehicle
from deploy.report import FrameRecorder, draw_scene, filmstrip_frame, read_trajectory
from deploy.scenes_cli import scene_files  # noqa: F401  (re-exported: the bench takes files or folders)
from sim_bridge.scene import load_scene

METHODS = ("fsvs", "flow_balance", "radial_flow_balance", "depth_reactive")
RUN_KEYS = ("scene", "method", "success", "reached_goal", "collided", "timeout", "min_dist_m", "traj_length_m",
            "sim_time_s", "wall_time_s", "steps")
COLOURS = {"fsvs": "tab:blue", "flow_balance": "tab:orange", "radial_flow_balance": "tab:green",
           "depth_reactive": "tab:purple"}


def run_config(base: dict, method: str, perception: str, speed: float, seed: int, run_id: int) -> dict:
    cfg = copy.deepcopy(base)
    cfg["vehicle"] = f"bench{run_id}"
    cfg["control"]["policy"].update(method=method, cruise_speed=speed)
    cfg["perception"]["mask_backend"] = perception
    cfg["sim"]["seed"] = seed
    return cfg


def fly_one(stack: Stack, scene_path: Path, keep_frames: bool) -> tuple[dict, list]:
    """One episode on a stack that has been reset to this scene."""
    rec = FrameRecorder(stack.session, stack.cfg["vehicle"], every=5) if keep_frames else None
    try:
        result = stack.fly(load_scene(scene_path), on_done_timeout_s=1800, observer=rec.poll if rec else None)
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
    prefix = scene_name.split("_")[0]
    return prefix if prefix in SUITES else "other"


def report_md(runs: list[dict], methods: list[str], summary: dict, cfg: dict) -> str:
    scenes = sorted({r["scene"] for r in runs})
    suites = sorted({suite_of(s) for s in scenes})
    by = {(r["scene"], r["method"]): r for r in runs}
    vehicle = f"vehicle `{cfg.get('vehicle', 'sim')}` ({cfg.get('timing', 'lockstep')}), "
    lines = ["# Benchmark", "", f"Perception `{cfg['perception']}`, {vehicle}cruise {cfg['speed']} m/s, seed {cfg['seed']}, "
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
            if r is None:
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
                  cfg: dict) -> dict:
    """results.json, report.md and plots/ from the runs; returns the summary."""
    names = {p: load_scene(p).name for p in scenes}
    runs.sort(key=lambda r: (r["scene"], methods.index(r["method"])))
    summary = summarise(runs, methods)
    serial = sum(r["wall_time_s"] or 0.0 for r in runs)  # flight wall time as if run one after another
    wall = cfg.get("wall_time_s")
    cfg.update(flight_wall_time_sum_s=round(serial, 1), parallel_speedup=round(serial / wall, 2) if wall else None)
    (out / "results.json").write_text(json.dumps({"runs": runs, "summary": summary, "config": cfg}, indent=2))
    (out / "report.md").write_text(report_md(runs, methods, summary, cfg))
    (out / "plots").mkdir(exist_ok=True)
    for p in scenes:
        n = names[p]
        here = {r["method"]: r for r in runs if r["scene"] == n}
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
                runs.append({k: r.get(k) for k in RUN_KEYS} | {"scene": n, "method": m})
    return write_outputs(out, scenes, methods, runs, {}, cfg)


def run_bench(base_cfg: dict, scenes: list[Path], methods: list[str], perception: str, speed: float, seed: int,
              jobs: int, out: Path, vehicle: str = "sim") -> dict:
    out.mkdir(parents=True, exist_ok=True)
    (out / "plots").mkdir(exist_ok=True)
    names = {p: load_scene(p).name for p in scenes}
    if len(set(names.values())) != len(names):
        raise ValueError("scene names must be unique across the suite")
    tasks = [(p, m) for p in scenes for m in methods]
    runs, frames, lock = [], {}, threading.Lock()
    t0 = time.monotonic()
    bar = tqdm(total=len(tasks), unit="run", desc="bench")

    todo: queue.Queue = queue.Queue()
    for t in tasks:
        todo.put(t)

    def worker(j: int) -> None:
        """One stack per job, started once; every run is a reset of it (scene, output folder, method)."""
        first_method = tasks[0][1]
        stack = Stack(with_vehicle(run_config(base_cfg, first_method, perception, speed, seed, j), vehicle), scenes[0],
                      out / "_stacks" / f"job{j}").start()
        try:
            while True:
                try:
                    p, m = todo.get_nowait()
                except queue.Empty:
                    return
                stack.reset(p, out / m / names[p], policy={"method": m, "cruise_speed": speed})
                result, pairs = fly_one(stack, p, keep_frames=(m == "fsvs"))
                with lock:
                    runs.append({k: result.get(k) for k in RUN_KEYS} | {"scene": names[p], "method": m})
                    if pairs:
                        frames[names[p]] = pairs
                    bar.update(1)
                    bar.set_postfix_str(f"success {sum(r['success'] for r in runs)}/{len(runs)}")
        finally:
            stack.stop()

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        for f in [pool.submit(worker, j) for j in range(min(jobs, len(tasks)))]:
            f.result()
    bar.close()
    wall = time.monotonic() - t0
    cfg = {"perception": perception, "speed": speed, "seed": seed, "jobs": jobs, "methods": methods, "vehicle": vehicle,
           "timing": "realtime" if vehicle == "mavlink" else base_cfg["timing"]["mode"],
           "scenes": [str(p) for p in scenes], "wall_time_s": round(wall, 1)}
    summary = write_outputs(out, scenes, methods, runs, frames, cfg)
    return {"summary": summary, "wall_time_s": wall, "parallel_speedup": cfg["parallel_speedup"]}
