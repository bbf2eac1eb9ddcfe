"""The family table's arithmetic, markdown and picture (the flights: deploy/bench/families.py).

A column is one condition: (mask, speed, timing, load, world), named as `column` spells it. Clearance is
a run's min_dist_m: the vehicle's centre to the nearest building surface, as the judge measures it
(contact at 0.3 m, the vehicle's radius).
"""
from __future__ import annotations

import statistics
from pathlib import Path

from deploy.bench.benchmark import suite_of

CLEARANCE_TARGET_M = 1.0  # issue 23: no success closer than this, a GPS that wanders metres needs the margin
CONTACT_M = 0.3


def column(mask: str, speed: float, timing: str = "lockstep", load: int = 0, world: str = "kinematic") -> str:
    """A condition's column name; lockstep without load in the kinematic world is the bare name the shipped
    tables use."""
    name = f"{mask} {speed:g} m/s"
    if timing != "lockstep":
        name += f" {timing}"
    return name + (f" load {load}" if load else "") + (f" {world}" if world != "kinematic" else "")


def lockstep_of(name: str) -> str:
    """The column of the lockstep, unloaded counterpart of `name` (same mask and speed)."""
    return " ".join(name.split()[:3])


def suites_of(tab: dict) -> list[str]:
    return sorted(s for s in tab if s != "total") + ["total"]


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


def worst(results: dict, method: str, target: float = CLEARANCE_TARGET_M) -> dict:
    """{suite: {combo: {success_m, all_m, below_target}}}: the smallest clearance of the successful runs
    and of all runs (a collision's is contact), and whether a success came closer than `target`."""
    out: dict = {}
    for combo, doc in results.items():
        for r in doc["runs"]:
            if r["method"] != method or r["min_dist_m"] is None:
                continue
            for suite in (suite_of(r["scene"]), "total"):
                w = out.setdefault(suite, {}).setdefault(combo, {"success_m": None, "all_m": None})
                w["all_m"] = min(r["min_dist_m"], w["all_m"] if w["all_m"] is not None else r["min_dist_m"])
                if r["success"]:
                    prev = w["success_m"] if w["success_m"] is not None else r["min_dist_m"]
                    w["success_m"] = min(r["min_dist_m"], prev)
    for cells in out.values():
        for w in cells.values():
            w["below_target"] = w["success_m"] is not None and w["success_m"] < target
    return out


def closer_than_target(worst_tab: dict, names: list[str]) -> list[dict]:
    """The (family, combo) cells whose worst success breaks the target, in table order (total left out:
    it repeats its families)."""
    return [{"family": s, "combo": c, "clearance_m": worst_tab[s][c]["success_m"]}
            for c in names for s in suites_of(worst_tab)[:-1] if worst_tab[s].get(c, {}).get("below_target")]


def against_lockstep(results: dict, method: str, names: list[str]) -> dict:
    """{combo: {family: ...}} for every column beside its lockstep counterpart, over the scenes both
    flew: successes of each, this column's collisions, and the two flags of issue 23's target
    ("success within one scene of the lockstep result per family, and no collision in any run")."""
    out: dict = {}
    for combo in names:
        base = lockstep_of(combo)
        if base == combo or base not in results:
            continue
        mine = {r["scene"]: r for r in results[combo]["runs"] if r["method"] == method}
        theirs = {r["scene"]: r for r in results[base]["runs"] if r["method"] == method}
        rows: dict = {}
        for scene in sorted(mine.keys() & theirs.keys()):
            for suite in (suite_of(scene), "total"):
                row = rows.setdefault(suite, {"scenes": 0, "success": 0, "lockstep_success": 0, "collisions": 0})
                row["scenes"] += 1
                row["success"] += bool(mine[scene]["success"])
                row["lockstep_success"] += bool(theirs[scene]["success"])
                row["collisions"] += bool(mine[scene].get("collided"))
        for suite, row in rows.items():
            # the one-scene allowance is per family; the total would add the families' allowances up
            row["fewer"] = suite != "total" and row["success"] < row["lockstep_success"] - 1
            row["collided"] = row["collisions"] > 0
        out[combo] = {"lockstep": base, "families": rows}
    return out


def flown(results: dict, method: str) -> dict:
    """{combo: what was flown}: over the runs, the median of each run's median and p90 ground speed,
    the fastest moment, and the narrowest pass of a successful run."""
    out = {}
    for combo, doc in results.items():
        runs = [r for r in doc["runs"] if r["method"] == method]
        if not runs:
            continue  # a column read beside this run's, not flown yet
        passes = [r["min_dist_m"] for r in runs if r["success"] and r["min_dist_m"] is not None]
        out[combo] = {"ground_speed_median_mps": statistics.median(r["ground_speed_median_mps"] for r in runs),
                      "ground_speed_p90_mps": statistics.median(r["ground_speed_p90_mps"] for r in runs),
                      "ground_speed_max_mps": max(r["ground_speed_max_mps"] for r in runs),
                      "narrowest_pass_m": min(passes) if passes else None}
    return out


def missed(results: dict, method: str, names: list[str], cruise: dict, top_airspeed: float) -> list[dict]:
    """Every run that missed, per column: how (contact or time limit), its clearance, time and wind;
    `beyond_airframe` when the mean headwind plus the cruise speed exceeds the top airspeed at the
    tilt limit (physics, not the loop: the issue's rule; reported apart)."""
    out = []
    for combo in names:
        for r in results.get(combo, {}).get("runs", []):
            if r["method"] != method or r["success"]:
                continue
            head = r.get("headwind_mps")
            beyond = head is not None and head + cruise[combo] > top_airspeed
            out.append({"column": combo, "scene": r["scene"], "how": "contact" if r.get("collided") else
                        "time limit" if r.get("timeout") else "stopped", "min_dist_m": r.get("min_dist_m"),
                        "sim_time_s": r.get("sim_time_s"), "headwind_mps": head,
                        "crosswind_mps": r.get("crosswind_mps"), "beyond_airframe": beyond})
    return out


def missed_md(rows: list[dict]) -> list[str]:
    if not rows:
        return ["", "Runs that missed: none"]
    lines = ["", "Runs that missed (wind: the mean's head- and crosswind parts along the route, m/s; "
             "**beyond the airframe**: headwind + cruise above the top airspeed, physics, not the loop)", "",
             "| column | scene | how | clearance m | time s | headwind | crosswind |", "|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["beyond_airframe"], r["column"], r["scene"])):
        how = r["how"] + (" **beyond the airframe**" if r["beyond_airframe"] else "")
        lines.append(f"| {r['column']} | {r['scene']} | {how} | {_m(r['min_dist_m'])} | {_m(r['sim_time_s'])} | "
                     f"{_m(r['headwind_mps'])} | {_m(r['crosswind_mps'])} |")
    return lines


def _m(v) -> str:
    return "–" if v is None else f"{round(v, 1) + 0.0:.1f}"  # never "-0.0"


def markdown(tab: dict, names: list[str], command: str, speeds: dict | None = None, worst_tab: dict | None = None,
             target: float = CLEARANCE_TARGET_M, compared: dict | None = None,
             missed_rows: list[dict] | None = None) -> str:
    def cell(v):
        if v is None:
            return "–"
        ok, n, d = v
        return f"{ok}/{n}" + (f" ({statistics.median(d):.1f} m)" if d else "")
    suites = suites_of(tab)
    lines = [f"`{command}`", "", "Success per family (median clearance of the successful runs)", "",
             "| family | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    lines += [f"| {s} | " + " | ".join(cell(tab[s].get(c)) for c in names) + " |" for s in suites]
    if worst_tab is not None:
        lines += worst_md(worst_tab, names, target)
    if compared:
        lines += compared_md(compared)
    if missed_rows is not None:
        lines += missed_md(missed_rows)
    if speeds:
        lines += ["", "Flown: ground speed over the runs (median of the runs' medians and p90s, the fastest "
                  "moment), narrowest pass", "", "| | median m/s | p90 m/s | max m/s | narrowest pass m |",
                  "|---|---|---|---|---|"]
        for c in names:
            if c not in speeds:
                continue
            f = speeds[c]
            lines.append(f"| {c} | {f['ground_speed_median_mps']:.1f} | {f['ground_speed_p90_mps']:.1f} | "
                         f"{f['ground_speed_max_mps']:.1f} | {_m(f['narrowest_pass_m'])} |")
    return "\n".join(lines) + "\n"


def worst_md(worst_tab: dict, names: list[str], target: float) -> list[str]:
    def cell(w):
        if w is None:
            return "–"
        ok = f"**{_m(w['success_m'])}**" if w["below_target"] else _m(w["success_m"])
        return f"{ok} / {_m(w['all_m'])}"
    lines = ["", f"Worst clearance per family [m]: successful runs / all runs (contact at {CONTACT_M:g} m); "
             f"**bold**: a success closer than the {target:g} m target", "",
             "| family | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    lines += [f"| {s} | " + " | ".join(cell(worst_tab[s].get(c)) for c in names) + " |" for s in suites_of(worst_tab)]
    close = closer_than_target(worst_tab, names)
    lines += ["", f"Successes closer than {target:g} m: " +
              (", ".join(f"{b['family']} at {b['combo']} ({b['clearance_m']:.2f} m)" for b in close) or "none")]
    return lines


def compared_md(compared: dict) -> list[str]:
    names = list(compared)
    fams = sorted({s for c in compared.values() for s in c["families"]} - {"total"}) + ["total"]

    def cell(row):
        if row is None:
            return "–"
        flags = (["**more than one scene fewer**"] if row["fewer"] else []) + \
            ([f"**{row['collisions']} collision{'s' * (row['collisions'] > 1)}**"] if row["collided"] else [])
        return f"{row['success']}/{row['scenes']} vs {row['lockstep_success']}/{row['scenes']}" + \
            "".join(f", {f}" for f in flags)
    broken = [f"{s} at {c}" for c in names for s, row in compared[c]["families"].items()
              if s != "total" and (row["fewer"] or row["collided"])]
    return ["", "Against lockstep (same mask and speed, the scenes both flew): success here vs lockstep; flagged "
            "when more than one scene fewer in a family, or any collision", "",
            "| family | " + " | ".join(names) + " |", "|---|" + "---|" * len(names),
            *(f"| {s} | " + " | ".join(cell(compared[c]["families"].get(s)) for c in names) + " |" for s in fams),
            "", "Within one scene of lockstep per family, no collision: " +
            ("yes" if not broken else "no (" + ", ".join(broken) + ")")]


def plot(tab: dict, names: list[str], path: Path, worst_tab: dict | None = None,
         target: float = CLEARANCE_TARGET_M) -> None:
    """Success rate, median and worst clearance of the successes per family, one bar per column."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    suites = suites_of(tab)
    panels = 3 if worst_tab is not None else 2
    fig, axes = plt.subplots(panels, 1, figsize=(max(7, 1.1 * len(suites)), 3.2 * panels), sharex=True)
    width = 0.8 / max(1, len(names))
    x = np.arange(len(suites))
    for k, c in enumerate(names):
        cells = [tab[s].get(c) for s in suites]
        rate = [v[0] / v[1] if v else np.nan for v in cells]
        clear = [statistics.median(v[2]) if v and v[2] else np.nan for v in cells]
        off = (k - (len(names) - 1) / 2) * width
        bars = axes[0].bar(x + off, rate, width, label=c)
        axes[1].bar(x + off, clear, width)
        if worst_tab is not None:
            ws = [worst_tab.get(s, {}).get(c) for s in suites]
            low = [np.nan if w is None or w["success_m"] is None else w["success_m"] for w in ws]
            # a cell that breaks the target is outlined in red: the reader's eye goes there first
            edge = ["red" if w and w["below_target"] else "none" for w in ws]
            axes[2].bar(x + off, low, width, color=bars.patches[0].get_facecolor(), edgecolor=edge, linewidth=1.5)
            # every run's worst as a tick: a failed column has no bar but still shows how close it came
            every = [np.nan if w is None or w["all_m"] is None else w["all_m"] for w in ws]
            axes[2].plot(x + off, every, "_", color="k", ms=12, mew=2, label="worst of all runs" if k == 0 else None)
    axes[0].set(ylim=(0, 1.05), ylabel="success rate")
    axes[0].axhline(0.9, color="k", lw=0.6, ls=":")
    axes[1].set(ylabel="median clearance [m]")
    if worst_tab is not None:
        axes[2].set(ylabel="worst clearance [m]:\nbar a success's, tick any run's")
        axes[2].axhline(target, color="red", lw=0.8, ls="--", label=f"target {target:g} m")
        axes[2].axhline(CONTACT_M, color="k", lw=0.6, ls=":", label="contact")
        axes[2].legend(fontsize=7, loc="upper right")
    axes[-1].set_xticks(x, suites, rotation=30, ha="right", fontsize=8)
    axes[0].legend(fontsize=7, ncol=min(4, len(names)), loc="lower center", bbox_to_anchor=(0.5, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
