"""Soak: loop real-time flights of one scene for --duration seconds and watch every process's memory.

    python -m deploy.studies.soak --duration 600

One real-time stack (router, sim_bridge, perception, control, vehicle_io) stays up the whole time;
the launcher flies the scene, resets, flies it again, ..., each flight with the demo's recorder
attached as `skyservo demo` attaches it (frames.gif and commands.csv streamed to out/flight/,
trajectory.png, result.json with the services' stats). Every --interval seconds a thread reads
VmRSS from /proc/<pid>/status of the launcher, of every child and of their children (the sim's
render process, which is a new process after every reset, is one name: sim_bridge.render).

Writes soak.json (samples, flights, summary) and soak.png (RSS per process over time; relative to
the 1-minute value with the +-10 % band) and prints per process the RSS at 1 min, at the end, the
max, the change at the end and the largest growth after 1 min in %; PASS when no sample after the
first minute is more than --tolerance above the 1-minute value (the median of the samples in the
30 s from 1 min on).
"""
from __future__ import annotations

import json
import os
import sys
import threading
import time
import tracemalloc
from pathlib import Path

import numpy as np

from deploy.args import SCENES, Parser, finite, out_dir, positive
from deploy.bench import harness

# --- /proc ------------------------------------------------------------------------------------------

def rss_parts(pid: int) -> dict[str, float] | None:
    """VmRSS, RssAnon, RssFile, RssShmem of pid in MB, None once it is gone. RssShmem is the pages of
    shared memory this process has touched: Zenoh's SHM pools (16 MB each) of every publisher it
    receives from, mapped into every receiver and counted in each one's RSS."""
    out = {}
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(("VmRSS:", "RssAnon:", "RssFile:", "RssShmem:")):
                    k, v = line.split(":", 1)
                    out[k] = int(v.split()[0]) / 1024.0
    except (OSError, ValueError):
        return None
    return out if "VmRSS" in out else None


def rss_mb(pid: int) -> float | None:
    """Resident set size of pid in MB (VmRSS), None once it is gone."""
    parts = rss_parts(pid)
    return None if parts is None else parts["VmRSS"]


def child_pids(pid: int) -> list[int]:
    """Direct children of pid, from /proc/<pid>/task/*/children (every thread's own children)."""
    out: set[int] = set()
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return []
    for t in tasks:
        try:
            with open(f"/proc/{pid}/task/{t}/children") as f:
                out.update(int(c) for c in f.read().split())
        except (OSError, ValueError):
            continue
    return sorted(out)


def descendants(pid: int, skip: frozenset[int] = frozenset()) -> list[int]:
    """Children, grandchildren, ... of pid, parents before their children; a pid in `skip` is left
    out together with everything under it."""
    out, todo = [], [c for c in child_pids(pid) if c not in skip]
    while todo:
        c = todo.pop(0)
        out.append(c)
        todo.extend(g for g in child_pids(c) if g not in skip)
    return out


def role(pid: int) -> str:
    """A name for a child process that survives its restarts: what it runs, not its pid."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return "gone"
    if "resource_tracker" in cmd:
        return "resource_tracker"
    if "multiprocessing" in cmd and "spawn_main" in cmd:
        return "spawn"
    try:
        with open(f"/proc/{pid}/comm") as f:
            return f.read().strip() or "child"
    except OSError:
        return "child"


SPAWN_NAMES = {"sim_bridge": "render"}  # what a service's multiprocessing child is


def process_tree(roots: dict[str, int]) -> dict[str, int]:
    """{name: pid} of the roots and of all their descendants, named <root>.<role>[.<n>]."""
    out = dict(roots)
    root_pids = frozenset(roots.values())
    for name, pid in roots.items():
        seen: dict[str, int] = {}
        for c in descendants(pid, skip=root_pids):  # the launcher's children are roots of their own
            r = role(c)
            if r == "spawn":
                r = SPAWN_NAMES.get(name, "child")
            seen[r] = seen.get(r, 0) + 1
            out[f"{name}.{r}" + (f".{seen[r]}" if seen[r] > 1 else "")] = c
    return out


class RssSampler(threading.Thread):
    """Every `interval_s`: RSS of each process of process_tree(roots()), into samples."""

    def __init__(self, roots, interval_s: float = 5.0):
        super().__init__(daemon=True, name="rss-sampler")
        self.roots, self.interval_s = roots, interval_s
        self.t0 = time.monotonic()
        self.samples: list[tuple[float, dict[str, float]]] = []
        self.shmem: list[dict[str, float]] = []  # RssShmem per process, one dict per sample
        self.pids: dict[str, list[int]] = {}
        self._halt = threading.Event()
        self._lock = threading.Lock()

    def sample(self) -> dict[str, float]:
        row, shm = {}, {}
        if tracemalloc.is_tracing():
            row["launcher.python_heap"] = round(tracemalloc.get_traced_memory()[0] / 2**20, 1)
        for name, pid in process_tree(self.roots()).items():
            parts = rss_parts(pid)
            if parts is None:
                continue
            row[name] = round(parts["VmRSS"], 1)
            shm[name] = round(parts.get("RssShmem", 0.0), 1)
            seen = self.pids.setdefault(name, [])
            if pid not in seen:
                seen.append(pid)
        with self._lock:
            self.samples.append((round(time.monotonic() - self.t0, 2), row))
            self.shmem.append(shm)
        return row

    def run(self) -> None:
        while not self._halt.is_set():
            self.sample()
            self._halt.wait(self.interval_s)

    def stop(self) -> None:
        self._halt.set()
        if self.is_alive():
            self.join()

    def latest(self) -> dict[str, float]:
        with self._lock:
            return dict(self.samples[-1][1]) if self.samples else {}


# --- analysis ---------------------------------------------------------------------------------------

def summarize(samples: list[tuple[float, dict[str, float]]], ref_s: float = 60.0, tolerance: float = 0.10,
              shmem: list[dict[str, float]] | None = None) -> dict:
    """Per process: the reference RSS (median of the samples in [ref_s, ref_s + min(30 s, ref_s / 2)]),
    the RSS at the end, the max, the end's change and the largest growth of any sample after ref_s,
    relative to the reference; PASS when that growth is within tolerance. A drop is reported (min %)
    but is no failure: a process replaced on every reset (the sim's render process) starts small."""
    names = sorted({n for _, row in samples for n in row}, key=lambda n: (n != "launcher", n))
    window = min(30.0, ref_s / 2.0)
    rows = {}
    for n in names:
        series = [(t, row[n]) for t, row in samples if n in row]
        after = [(t, v) for t, v in series if t >= ref_s]
        if not after:
            rows[n] = {"ref_mb": None, "end_mb": series[-1][1], "max_mb": max(v for _, v in series),
                       "change_pct": None, "max_growth_pct": None, "min_pct": None, "pass": None}
            continue
        ref = float(np.median([v for t, v in after if t <= after[0][0] + window]))
        pct = lambda v, ref=ref: round(100.0 * (v - ref) / ref, 1) if ref > 0 else 0.0  # noqa: E731
        top, low = max(v for _, v in after), min(v for _, v in after)
        rows[n] = {"ref_mb": round(ref, 1), "end_mb": series[-1][1], "max_mb": max(v for _, v in series),
                   "max_after_ref_mb": top, "change_pct": pct(series[-1][1]), "max_growth_pct": pct(top),
                   "min_pct": pct(low), "pass": top <= ref * (1.0 + tolerance), "samples": len(series)}
        if shmem:
            i_ref = next(i for i, (t, row) in enumerate(samples) if t >= ref_s and n in row)
            i_end = max(i for i, (t, row) in enumerate(samples) if n in row)
            rows[n].update(shmem_ref_mb=shmem[i_ref].get(n), shmem_end_mb=shmem[i_end].get(n))
    judged = [r["pass"] for r in rows.values() if r["pass"] is not None]
    return {"ref_s": ref_s, "ref_window_s": window, "tolerance_pct": round(100 * tolerance, 1), "processes": rows,
            "pass": bool(judged) and all(judged)}


def table(summary: dict, pids: dict | None = None) -> str:
    ref = summary["ref_s"]
    head = (f"{'process':<28}{'@' + format(ref, 'g') + ' s MB':>10}{'end MB':>9}{'max MB':>9}"
            f"{'end %':>8}{'max %':>8}{'min %':>8}{'shm MB':>12}  verdict (max within +{summary['tolerance_pct']:g} %)")
    lines = [head, "-" * len(head)]
    fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731

    def shm(r):  # the Zenoh shared memory in that RSS, at the reference -> at the end
        a, b = r.get("shmem_ref_mb"), r.get("shmem_end_mb")
        return "-" if a is None or b is None else f"{a:.0f}->{b:.0f}"
    for n, r in summary["processes"].items():
        verdict = "n/a" if r["pass"] is None else ("PASS" if r["pass"] else "FAIL")
        n_pids = len((pids or {}).get(n, []))
        note = f"  ({n_pids} processes in turn)" if n_pids > 1 else ""
        lines.append(f"{n:<28}{fmt(r['ref_mb'], '10.1f')}{fmt(r['end_mb'], '9.1f')}{fmt(r['max_mb'], '9.1f')}"
                     f"{fmt(r['change_pct'], '+8.1f')}{fmt(r['max_growth_pct'], '+8.1f')}{fmt(r['min_pct'], '+8.1f')}"
                     f"{shm(r):>12}  {verdict}{note}")
    lines.append(f"overall: {'PASS' if summary['pass'] else 'FAIL'}")
    return "\n".join(lines)


def plot(rep: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    samples, summ = rep["samples"], rep["summary"]
    ref_s, tol = summ["ref_s"], summ["tolerance_pct"]
    fig, (ax, ar) = plt.subplots(2, 1, figsize=(12, 8), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    for n, r in summ["processes"].items():
        pts = [(t / 60.0, row[n]) for t, row in samples if n in row]
        if not pts:
            continue
        ts, vs = zip(*pts, strict=True)
        verdict = "" if r["pass"] is None else (" PASS" if r["pass"] else " FAIL")
        line, = ax.plot(ts, vs, lw=1.4, label=f"{n}: {r['ref_mb'] or 0:.0f} -> {vs[-1]:.0f} MB{verdict}")
        if r["ref_mb"]:
            ar.plot(ts, [100.0 * (v - r["ref_mb"]) / r["ref_mb"] for v in vs], lw=1.2, color=line.get_color())
    for f in rep["flights"]:
        for a in (ax, ar):
            a.axvline(f["t_start_s"] / 60.0, color="0.85", lw=0.6, zorder=0)
    for a in (ax, ar):
        a.axvline(ref_s / 60.0, color="k", ls=":", lw=1)
        a.grid(True, alpha=0.3)
    ar.axhspan(-tol, tol, color="g", alpha=0.08)
    ar.axhline(tol, color="g", ls="--", lw=0.8)
    ar.set_ylim(-3 * tol, 3 * tol)
    ax.set_ylim(0, None)
    ax.set_ylabel("RSS [MB]")
    ar.set_ylabel(f"change vs t={ref_s:g} s [%] (clipped)")
    ar.set_xlabel("wall time [min] (grey: a flight starts; dotted: the reference)")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ok = "PASS" if summ["pass"] else "FAIL"
    ax.set_title(f"soak: {len(rep['flights'])} real-time flights of {rep['scene']} in {rep['wall_s'] / 60:.1f} min; "
                 f"no process more than {tol:g} % above its 1-min RSS: {ok}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# --- the soak ---------------------------------------------------------------------------------------

def fly_once(stack, scene, scene_path: Path, flight_dir: Path, lam: float, first: bool, observe) -> dict:
    """One flight as `skyservo demo` flies it: recorder streaming frames.gif and commands.csv, then
    trajectory.png and result.json (with the services' stats)."""
    from deploy.report import FrameRecorder, plot_trajectory
    if not first:
        stack.reset(scene_path)  # into the sim's own --out, flight_dir, again
    rec = FrameRecorder(stack.session, stack.cfg["vehicle"], gif_path=flight_dir / "frames.gif",
                        commands_path=flight_dir / "commands.csv", lam=lam)
    try:
        def observer():
            rec.poll()
            observe()
        result = stack.fly(scene, on_done_timeout_s=scene.time_limit_s + 120.0, observer=observer)
        rec.poll()
    finally:
        rec.close()
    result["services"] = stack.stats()
    result["gif_frames"] = rec.gif.n
    result["commands"] = rec.n_commands
    plot_trajectory(scene, flight_dir / "trajectory.csv", result, flight_dir / "trajectory.png")
    (flight_dir / "result.json").write_text(json.dumps(result, indent=2))
    return result


def run(*, scene: str = str(SCENES / "head_on.yaml"), duration: float = 600.0, interval: float = 5.0,
        ref_s: float = 60.0, tolerance: float = 10.0, perception: str | None = None, tracemalloc_frames: int = 0,
        out: str = "out/soak", seed: int = 0, config: harness.ConfigOptions = harness.REALTIME) -> dict:
    """The soak; soak.json's content (its summary's `pass` is the verdict)."""
    command = harness.command(parser(), locals())
    from tqdm import tqdm

    from deploy.stack.launcher import Stack, with_vehicle
    from sim_bridge.scene import load_scene
    scene_path = Path(scene)
    scene = load_scene(scene_path)  # fail before starting anything on a bad file
    cfg = with_vehicle(config.load(timing="realtime", seed=seed), "sim")
    if perception:
        cfg["perception"]["mask_backend"] = perception
    lam = float(cfg["control"]["policy"]["lam"])
    out = out_dir(out)
    flight_dir = out / "flight"
    flight_dir.mkdir(parents=True, exist_ok=True)
    ref_s = ref_s if duration >= 2 * ref_s else round(duration / 3.0, 1)
    rep = {"command": command, "scene": scene.name, "duration_s": duration,
           "interval_s": interval, "timing": "realtime", "perception": cfg["perception"]["mask_backend"],
           "load_average_start": [round(v, 2) for v in os.getloadavg()], "cpus": os.cpu_count(), "flights": []}
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401  the demo imports it after its first flight: count it from the start

    from deploy.report import bound_malloc
    rep["malloc_bounded"] = bound_malloc()
    t_start = time.monotonic()
    with Stack(cfg, str(scene_path), flight_dir) as stack:
        sampler = RssSampler(lambda: {"launcher": os.getpid(), **{n: p.pid for n, p in stack.procs.items()}},
                             interval)
        sampler.t0 = t_start
        if tracemalloc_frames:
            tracemalloc.start(tracemalloc_frames)
        snap_ref = []
        sampler.start()
        bar = tqdm(total=round(duration), unit="s", desc="soak", mininterval=1.0,
                   bar_format="{desc} {n:.0f}/{total} s |{bar}| {elapsed} {postfix}")
        last = [0.0]

        def observe():
            now = time.monotonic() - t_start
            if now - last[0] >= 1.0:
                bar.update(min(now, duration) - bar.n)
                last[0] = now
                rss = sampler.latest()
                bar.set_postfix_str(f"flight {len(rep['flights']) + 1}, launcher {rss.get('launcher', 0):.0f} MB, "
                                    f"total {sum(rss.values()):.0f} MB", refresh=False)
        try:
            while time.monotonic() - t_start < duration:
                t0 = time.monotonic() - t_start
                r = fly_once(stack, scene, scene_path, flight_dir, lam, not rep["flights"], observe)
                t1 = time.monotonic() - t_start
                rep["flights"].append({"i": len(rep["flights"]), "t_start_s": round(t0, 1), "t_end_s": round(t1, 1),
                                       **{k: r.get(k) for k in ("success", "collided", "timeout", "min_dist_m",
                                                                "sim_time_s", "missed_setpoints", "gif_frames",
                                                                "commands")}})
                observe()
                if tracemalloc_frames and not snap_ref and time.monotonic() - t_start >= ref_s:
                    snap_ref.append(tracemalloc.take_snapshot())
        finally:
            sampler.sample()
            sampler.stop()
            bar.close()
    rep["wall_s"] = round(time.monotonic() - t_start, 1)
    rep["load_average_end"] = [round(v, 2) for v in os.getloadavg()]
    rep["pids"] = sampler.pids
    rep["samples"] = sampler.samples
    rep["rss_shmem_mb"] = sampler.shmem
    rep["summary"] = summarize(sampler.samples, ref_s, tolerance / 100.0, sampler.shmem)
    if tracemalloc_frames and snap_ref:
        rep["tracemalloc_growth"] = tracemalloc_growth(snap_ref[0], tracemalloc.take_snapshot())
        tracemalloc.stop()
        print("launcher's Python allocations that grew most after the first flight past the reference:")
        for g in rep["tracemalloc_growth"][:10]:
            print(f"  {g['kb']:+9.1f} kB {g['count']:+7d}  {g['where']}")
    ok = sum(1 for f in rep["flights"] if f["success"])
    rep["flights_ok"] = ok
    harness.write(out, "soak", rep, plot)
    print(f"{len(rep['flights'])} flights of {scene.name} ({ok} reached the goal) in {rep['wall_s']:.0f} s; "
          f"RSS every {interval:g} s; {out / 'soak.json'}, {out / 'soak.png'}")
    print(table(rep["summary"], rep["pids"]))
    return rep


def tracemalloc_growth(before, after, n: int = 25) -> list[dict]:
    """The launcher's Python allocation sites that grew most between two snapshots."""
    stats = after.compare_to(before, "traceback")
    out = []
    for st in stats[:n]:
        frames = [f"{f.filename.split('site-packages/')[-1]}:{f.lineno}" for f in st.traceback]
        out.append({"kb": round(st.size_diff / 1024, 1), "count": st.count_diff,
                    "where": " <- ".join(frames[::-1][:4])})
    return out


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.studies.soak", __doc__)
    ap.add_argument("--scene", help="scene file")
    ap.add_argument("--interval", type=positive, help="seconds between RSS samples")
    ap.add_argument("--ref-s", type=positive, help="the reference sample's time (a third of --duration when that "
                    "is shorter than twice this)")
    ap.add_argument("--tolerance", type=finite, help="allowed growth over the reference [%%]")
    ap.add_argument("--perception", choices=["learned", "oracle"], help="mask backend (default: the config's, learned)")
    ap.add_argument("--tracemalloc", dest="tracemalloc_frames", type=int, metavar="FRAMES",
                    help="trace the launcher's Python allocations (FRAMES deep) and print the sites that grew")
    return harness.add_options(ap, run, duration="seconds of looping flights; the flight under way at the end is "
                               "finished")


def main(argv=None) -> int:
    return harness.main(parser(), run, argv, passed=lambda rep: rep["summary"]["pass"])


if __name__ == "__main__":
    sys.exit(main())
