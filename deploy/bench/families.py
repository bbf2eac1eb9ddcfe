"""`python -m deploy.bench.families`: success per scene family, cruise speed and mask, in one table.

Generates `--n` scenes of every family at `--seed` (sim_bridge/families.py; the reporting seed by
default, never the tuning one), adds `--extra` scene files or folders (the public suite, a
`scenes generate` folder), and runs the bench (deploy/bench/benchmark.py) once per (mask, speed) into
`--out/<mask>_<speed>/`. Scenes already in a complete results.json there are read, not flown again:
only the missing ones fly (into `part_<k>/`) and are merged in, so a stopped run goes on where it
stopped and a larger `--n` flies only the new scenes (a lockstep flight is deterministic). Writes
families.md, families.json and families.png (success rate per family, one bar per mask and speed) into
`--report` (the shipped ones: `--report docs/results`).
"""
from __future__ import annotations

import functools
import itertools
import json
import statistics
import sys
from pathlib import Path

from deploy.args import Parser, positive_int
from deploy.bench import harness
from deploy.bench.benchmark import run_bench, suite_of, summarise
from services.control.laws import METHODS
from sim_bridge.families import FAMILIES, REPORTING_SEED
from sim_bridge.scene import load_scene, scene_files
from sim_bridge.scenegen import generate, write


def table(results: dict, method: str) -> dict:
    """{suite: {combo: [successes, runs, clearances of the successful runs]}} from {combo: results.json}."""
    out: dict = {}
    for combo, doc in results.items():
        for r in doc["runs"]:
            if r["method"] != method:
                continue
            clear = [r["min_dist_m"]] if r["success"] and r["min_dist_m"] is not None else []
            for suite in (suite_of(r["scene"]), "total"):
                ok, n, dists = out.setdefault(suite, {}).setdefault(combo, [0, 0, []])
                out[suite][combo] = [ok + bool(r["success"]), n + 1, dists + clear]
    return out


def flown(results: dict, method: str) -> dict:
    """{combo: what was flown}: over the runs, the median of each run's median and p90 ground speed,
    the fastest moment, and the narrowest pass of a successful run."""
    out = {}
    for combo, doc in results.items():
        runs = [r for r in doc["runs"] if r["method"] == method]
        passes = [r["min_dist_m"] for r in runs if r["success"] and r["min_dist_m"] is not None]
        out[combo] = {"ground_speed_median_mps": statistics.median(r["ground_speed_median_mps"] for r in runs),
                      "ground_speed_p90_mps": statistics.median(r["ground_speed_p90_mps"] for r in runs),
                      "ground_speed_max_mps": max(r["ground_speed_max_mps"] for r in runs),
                      "narrowest_pass_m": min(passes) if passes else None}
    return out


def markdown(tab: dict, names: list[str], command: str, speeds: dict | None = None) -> str:
    def cell(v):
        if v is None:
            return "–"
        ok, n, d = v
        return f"{ok}/{n}" + (f" ({statistics.median(d):.1f} m)" if d else "")
    suites = sorted(s for s in tab if s != "total") + ["total"]
    lines = [f"`{command}`", "", "Success per family (median clearance of the successful runs)", "",
             "| family | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    lines += [f"| {s} | " + " | ".join(cell(tab[s].get(c)) for c in names) + " |" for s in suites]
    if speeds:
        lines += ["", "Flown: ground speed over the runs (median of the runs' medians and p90s, the fastest "
                  "moment), narrowest pass", "", "| | median m/s | p90 m/s | max m/s | narrowest pass m |",
                  "|---|---|---|---|---|"]
        for c in names:
            f = speeds[c]
            narrow = "–" if f["narrowest_pass_m"] is None else f"{f['narrowest_pass_m']:.1f}"
            lines.append(f"| {c} | {f['ground_speed_median_mps']:.1f} | {f['ground_speed_p90_mps']:.1f} | "
                         f"{f['ground_speed_max_mps']:.1f} | {narrow} |")
    return "\n".join(lines) + "\n"


def plot(tab: dict, names: list[str], path: Path) -> None:
    """Success rate and median clearance per family, one bar per mask and speed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    suites = sorted(s for s in tab if s != "total") + ["total"]
    fig, axes = plt.subplots(2, 1, figsize=(max(7, 1.1 * len(suites)), 6.4), sharex=True)
    width = 0.8 / max(1, len(names))
    x = np.arange(len(suites))
    for k, c in enumerate(names):
        cells = [tab[s].get(c) for s in suites]
        rate = [v[0] / v[1] if v else np.nan for v in cells]
        clear = [statistics.median(v[2]) if v and v[2] else np.nan for v in cells]
        off = (k - (len(names) - 1) / 2) * width
        axes[0].bar(x + off, rate, width, label=c)
        axes[1].bar(x + off, clear, width)
    axes[0].set(ylim=(0, 1.05), ylabel="success rate")
    axes[0].axhline(0.9, color="k", lw=0.6, ls=":")
    axes[1].set(ylabel="median clearance [m]")
    axes[1].set_xticks(x, suites, rotation=30, ha="right", fontsize=8)
    axes[0].legend(fontsize=7, ncol=min(4, len(names)), loc="lower center", bbox_to_anchor=(0.5, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def complete(path: Path) -> dict | None:
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return None if doc.get("interrupted") else doc


@functools.cache
def scene_name(path: Path) -> str:
    """A scene file's name, parsed once: every (mask, speed) asks for every file's."""
    return load_scene(path).name


def missing(doc: dict | None, files: list[Path], method: str) -> list[Path]:
    """The scene files that `doc` holds no run of `method` for."""
    done = {r["scene"] for r in doc["runs"] if r["method"] == method} if doc else set()
    return [p for p in files if scene_name(p) not in done]


def merged(doc: dict | None, part: dict, files: list[Path], method: str) -> dict:
    """doc's runs plus part's, only those of `files`, with the summary over them."""
    names = {scene_name(p) for p in files}
    runs = [r for r in (doc["runs"] if doc else []) + part["runs"] if r["scene"] in names and r["method"] == method]
    parts = (doc or {}).get("parts", [doc["config"]] if doc else []) + [part["config"]]
    return {"runs": runs, "summary": summarise(runs, [method]), "config": part["config"], "parts": parts}


def fly(cfg: dict, files: list[Path], method: str, mask: str, speed: float, jobs: int, where: Path) -> dict:
    """results.json of `where` with every scene of `files` in it, flying only the missing ones."""
    doc = complete(where / "results.json")
    todo = missing(doc, files, method)
    if todo:
        part = where if doc is None else where / f"part_{len(doc.get('parts', [doc]))}"
        print(f"family_bench: {mask} {speed:g} m/s: {len(todo)} of {len(files)} scenes into {part}",
              file=sys.stderr, flush=True)
        run_bench(cfg, todo, [method], mask, speed, 0, jobs, part)
        new = complete(part / "results.json")
        if new is None:
            raise SystemExit(f"family_bench: {part}: the bench did not finish")
        if doc is not None:
            (where / "results.json").write_text(json.dumps(merged(doc, new, files, method), indent=1) + "\n")
    return complete(where / "results.json")


def run(*, families: str = ",".join(FAMILIES), n: int = 10, extra: tuple[str, ...] = (), speeds: str = "2,4,6",
        masks: str = "learned,oracle", method: str = "fsvs", jobs: int = 2, out: str = "out/families",
        report: str = "out/families", name: str = "families", seed: int = REPORTING_SEED,
        config: harness.ConfigOptions = harness.LOCKSTEP) -> dict:
    """Fly what is missing and table it; <name>.json's content (also written as <name>.md, <name>.png)."""
    command = harness.command(parser(), locals())
    out = Path(out)
    cfg = config.load()
    files = []
    for fam in families.split(","):
        files += write(generate(n, seed, fam), out / "scenes" / fam)
    files += scene_files(list(extra))
    wanted = {scene_name(p) for p in files}
    results, names = {}, []
    for mask, speed in itertools.product(masks.split(","), [float(v) for v in speeds.split(",")]):
        combo = f"{mask} {speed:g} m/s"
        names.append(combo)
        doc = fly(cfg, files, method, mask, speed, jobs, out / f"{mask}_{speed:g}")
        results[combo] = {"runs": [r for r in doc["runs"] if r["scene"] in wanted]}
    tab, flown_at = table(results, method), flown(results, method)
    md = markdown(tab, names, command, flown_at)
    rep = {"command": command, "table": tab, "flown": flown_at}
    harness.write(report, name, rep, lambda rep, path: plot(tab, names, path))
    (Path(report) / f"{name}.md").write_text(md)
    print(md)
    return rep


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.bench.families", __doc__)
    ap.add_argument("--families", help="comma-separated")
    ap.add_argument("--n", type=positive_int, help="scenes per family")
    ap.add_argument("--extra", nargs="*", help="more scene files or folders")
    ap.add_argument("--speeds", help="cruise speeds, m/s, comma-separated")
    ap.add_argument("--masks", help="comma-separated: learned, oracle")
    ap.add_argument("--method", choices=METHODS, help="the control method flown")
    ap.add_argument("--jobs", type=positive_int, help="stacks flying in parallel")
    ap.add_argument("--report", help="where <name>.{md,json,png} go")
    ap.add_argument("--name", help="the report files' name")
    return harness.add_options(ap, run, out="where the generated scenes and the flights go (created)",
                               seed="the families' seed (sim_bridge/families.py: the reporting seed; the flights' "
                               "own seed is 0)")


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
