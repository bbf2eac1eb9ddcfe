"""`python -m deploy.bench.families`: success and clearance per scene family, cruise speed and mask, in one table.

Generates `--n` scenes of every family at `--seed` (sim_bridge/families.py; the reporting seed by
default, never the tuning one), adds `--extra` scene files or folders (the public suite, a
`scenes generate` folder), and runs the bench (deploy/bench/benchmark.py) once per (mask, speed) into
`--out/<mask>_<speed>[_<timing>][_load<N>]/` (lockstep without load is the bare `<mask>_<speed>`: the
folders of before). Scenes already in a complete results.json there are read, not flown again:
only the missing ones fly (into `part_<k>/`) and are merged in, so a stopped run goes on where it
stopped and a larger `--n` flies only the new scenes (a lockstep flight is deterministic); a folder
of another timing or load is refused, never merged. `--beside` adds columns of other conditions
already in `--out`, read only (a real-time run: its lockstep counterpart), and each column that has
a lockstep counterpart is compared with it. Writes families.md, families.json and families.png
(success rate, median and worst clearance per family, one bar per column) into `--report` (the
shipped ones: `--report docs/results`).
"""
from __future__ import annotations

import functools
import itertools
import json
import re
import sys
from pathlib import Path

from common.settings.worlds import world_name
from deploy.args import Parser, UsageError, finite, positive_int
from deploy.bench import families_report as tables
from deploy.bench import harness
from deploy.bench.benchmark import WIND_KEYS, run_bench, summarise
from services.control.laws import METHODS
from sim_bridge.families import FAMILIES, REPORTING_SEED
from sim_bridge.scene import load_scene, scene_files
from sim_bridge.scenegen import generate, write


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


Condition = tuple[str, int, str]  # (timing, load, world)
BASE_WORLD = "kinematic"  # the world every result before the airframe was flown in


def folder(mask: str, speed: float, timing: str = "lockstep", load: int = 0, world: str = BASE_WORLD) -> str:
    """A condition's folder under --out; lockstep without load in the kinematic world keeps the name of
    before, so those folders are still read."""
    return f"{mask}_{speed:g}" + (f"_{timing}" if timing != "lockstep" else "") + (f"_load{load}" if load else "") \
        + (f"_{world}" if world != BASE_WORLD else "")


def condition_of(doc: dict) -> Condition:
    """(timing, load, world) a results.json was flown in; a bench before --load flew none, one before
    the airframe flew the kinematic world."""
    cfg = doc.get("config", {})
    return cfg.get("timing", "lockstep"), cfg.get("load", 0), cfg.get("world", BASE_WORLD)


def conditions(text: str) -> list[Condition]:
    """--beside's words, e.g. "lockstep,realtime,realtime_load2,lockstep_harsh", as (timing, load, world)."""
    out = []
    for word in filter(None, text.split(",")):
        m = re.fullmatch(r"(lockstep|realtime)(?:_load(\d+))?(?:_([a-z]+))?", word)
        if not m:
            raise UsageError(f"--beside {text}: {word!r} is not TIMING[_loadN][_WORLD] (lockstep, realtime_load2, "
                             "lockstep_calm)")
        out.append((m[1], int(m[2] or 0), m[3] or BASE_WORLD))
    return out


def read(where: Path, cond: Condition) -> dict | None:
    """The complete results.json of `where`, refused if it was flown in another condition: a real-time
    result merged into a lockstep one would be neither."""
    doc = complete(where / "results.json")
    if doc is not None and condition_of(doc) != cond:
        was, had, world = condition_of(doc)
        raise UsageError(f"{where}: flown in {was} with load {had} in world {world}, not {cond[0]} with load "
                         f"{cond[1]} in world {cond[2]}: move it, or name another --out")
    return doc


def fly(cfg: dict, files: list[Path], method: str, mask: str, speed: float, jobs: int, where: Path,
        load: int = 0) -> dict:
    """results.json of `where` with every scene of `files` in it, flying only the missing ones."""
    timing, world = cfg["timing"]["mode"], world_name(cfg)
    doc = read(where, (timing, load, world))
    todo = missing(doc, files, method)
    if todo:
        part = where if doc is None else where / f"part_{len(doc.get('parts', [doc]))}"
        print(f"family_bench: {tables.column(mask, speed, timing, load, world)}: {len(todo)} of {len(files)} scenes "
              f"into {part}", file=sys.stderr, flush=True)
        run_bench(cfg, todo, [method], mask, speed, 0, jobs, part, load=load)
        new = complete(part / "results.json")
        if new is None:
            raise SystemExit(f"family_bench: {part}: the bench did not finish")
        if doc is not None:
            (where / "results.json").write_text(json.dumps(merged(doc, new, files, method), indent=1) + "\n")
    return complete(where / "results.json")


LOCKSTEP_JOBS = 2


def with_wind(run: dict, where: Path) -> dict:
    """The run with its wind, from its own result.json where results.json predates the wind keys."""
    if "headwind_mps" in run:
        return run
    for f in sorted(where.glob(f"**/{run['method']}/{run['scene']}/result.json")):
        try:
            world = json.loads(f.read_text()).get("world") or {}
        except (OSError, ValueError):
            continue
        return run | {k: world.get(k) for k in WIND_KEYS}
    return run


def run(*, families: str = ",".join(FAMILIES), n: int = 10, extra: tuple[str, ...] = (), speeds: str = "2,4,6",
        masks: str = "learned,oracle", method: str = "fsvs", jobs: int | None = None, load: int = 0,
        beside: str | None = None, clearance_target: float = tables.CLEARANCE_TARGET_M, out: str = "out/families",
        report: str = "out/families", name: str = "families", seed: int = REPORTING_SEED,
        config: harness.ConfigOptions = harness.LOCKSTEP) -> dict:
    """Fly what is missing and table it; <name>.json's content (also written as <name>.md, <name>.png)."""
    command = harness.command(parser(), locals())
    if load < 0:
        raise UsageError(f"--load {load}: expected 0 or more busy processes")
    out = Path(out)
    cfg = config.load()
    timing, world = cfg["timing"]["mode"], world_name(cfg)
    jobs = jobs or (harness.REALTIME_JOBS if timing == "realtime" else LOCKSTEP_JOBS)
    flown = (timing, load, world)
    others = conditions(beside if beside is not None else "" if flown == ("lockstep", 0, BASE_WORLD) else "lockstep")
    columns = list(dict.fromkeys(others + [flown]))  # the flown condition last, once
    files = []
    for fam in families.split(","):
        files += write(generate(n, seed, fam), out / "scenes" / fam)
    files += scene_files(list(extra))
    wanted = {scene_name(p) for p in files}
    results, names, where, cruise = {}, [], {}, {}
    for mask, speed in itertools.product(masks.split(","), [float(v) for v in speeds.split(",")]):
        for cond in columns:
            combo = tables.column(mask, speed, *cond)
            names.append(combo)
            here = out / folder(mask, speed, *cond)
            where[combo], cruise[combo] = str(here), speed
            if cond == flown:
                doc = fly(cfg, files, method, mask, speed, jobs, here, load)
            else:
                doc = read(here, cond) or {"runs": []}  # beside: read, never flown by this command
            results[combo] = {"runs": [with_wind(r, here) for r in doc["runs"] if r["scene"] in wanted]}
    tab, flown_at = tables.table(results, method), tables.flown(results, method)
    worst_tab = tables.worst(results, method, clearance_target)
    compared = tables.against_lockstep(results, method, names)
    missed = tables.missed(results, method, names, cruise, float(cfg["airframe"]["top_speed"]))
    md = tables.markdown(tab, names, command, flown_at, worst_tab, clearance_target, compared, missed)
    rep = {"command": command, "table": tab, "flown": flown_at, "clearance_target_m": clearance_target,
           "worst_clearance": worst_tab, "closer_than_target": tables.closer_than_target(worst_tab, names),
           "against_lockstep": compared, "missed": missed, "folders": where}
    harness.write(report, name, rep, lambda rep, path: tables.plot(tab, names, path, worst_tab, clearance_target))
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
    ap.add_argument("--jobs", type=positive_int, help=f"stacks flying in parallel (default {LOCKSTEP_JOBS}, in real "
                    f"time {harness.REALTIME_JOBS})")
    ap.add_argument("--load", type=int, help="CPU-bound busy processes beside the flights (its own folders)")
    ap.add_argument("--beside", help="more columns, read from --out and never flown: comma-separated conditions, "
                    "lockstep, realtime, realtime_load2 (default: lockstep for a run in real time or under load)")
    ap.add_argument("--clearance-target", type=finite, help="worst clearance [m] a success must keep; closer ones "
                    "are marked")
    ap.add_argument("--report", help="where <name>.{md,json,png} go")
    ap.add_argument("--name", help="the report files' name")
    return harness.add_options(ap, run, out="where the generated scenes and the flights go (created)",
                               seed="the families' seed (sim_bridge/families.py: the reporting seed; the flights' "
                               "own seed is 0)")


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
