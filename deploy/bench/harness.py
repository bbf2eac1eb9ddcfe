"""What every measurement tool shares (deploy/bench/latency.py and families.py, deploy/studies/*): its
common options and how they are read back, the command line that reproduces a result, where the
result goes, rounds that alternate conditions, and the cost tools' ratio picture.

A tool is a module with `run(*, ...) -> dict`: its settings are keywords with their defaults, written
there only (the parser takes its defaults from run's signature), and it returns what it writes. Its
`main(argv=None)` parses the command line into those keywords:

    def parser(ap=None):
        ap = ap or harness.parser("python -m deploy.studies.soak", __doc__)
        ap.add_argument("--interval", type=positive, help="seconds between RSS samples")
        return harness.add_options(ap, run, duration="seconds of looping flights")

    def main(argv=None) -> int:
        return harness.main(parser(), run, argv)

Tools call each other's run() with keywords, and so do the tests.
"""
from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import os
import shlex
import statistics
from collections.abc import Callable, Sequence
from pathlib import Path

from common import config as config_module
from deploy.args import Parser, UsageError, positive, positive_int, reported

SEED_HELP = "seed of every flight (sim.seed: sensor noise, the CEM)"


@dataclasses.dataclass(frozen=True)
class ConfigOptions:
    """The config options (common.config.add_arguments) as values. A tool's run() takes them as
    `config`, loads its config from them, hands them on to the tools it calls, and writes them into
    its command line. A default other than None in a tool's signature (faults: timing="realtime") is
    that tool's default of the option."""
    file: str | None = None
    vehicle_id: str | None = None
    router: str | None = None
    zenoh_config: str | None = None
    timing: str | None = None
    world: str | None = None
    set: tuple[str, ...] = ()

    def dests(self) -> dict:
        """{argparse dest: value}: --config's dest is `config`."""
        d = dataclasses.asdict(self)
        d["config"] = d.pop("file")
        d["set"] = list(self.set)
        return d

    @classmethod
    def from_dests(cls, d: dict) -> ConfigOptions:
        """The inverse of dests(), from parsed arguments."""
        return cls(**{f.name: d.get("config" if f.name == "file" else f.name) for f in dataclasses.fields(cls)
                      if f.name != "set"}, set=tuple(d.get("set") or ()))

    def load(self, timing: str | None = None, seed: int | None = None) -> dict:
        """The config (defaults <- file <- environment <- these options). timing: the one mode the tool
        flies in; a --timing that says otherwise is a usage error, not ignored. seed: sim.seed (the
        tool's --seed, when it seeds its flights)."""
        if timing and self.timing and self.timing != timing:
            raise UsageError(f"--timing {self.timing}: this tool flies in {timing} only")
        cfg = config_module.from_args(argparse.Namespace(**self.dests()))
        if timing:
            cfg["timing"]["mode"] = timing
        if seed is not None:
            cfg["sim"]["seed"] = seed
        return cfg


DEFAULT_CONFIG = ConfigOptions()  # the config as its file and the environment say
REALTIME = ConfigOptions(timing="realtime")  # the default of a tool that flies in real time
LOCKSTEP = ConfigOptions(timing="lockstep")
CONFIG_DESTS = tuple(DEFAULT_CONFIG.dests())
# A real-time flight runs against the wall clock: every other stack flying beside it is load on it, so the
# benches fly one at a time in real time unless told otherwise
REALTIME_JOBS = 1


def parser(prog: str, doc: str | None) -> Parser:
    """A tool's parser: `prog` as the command it is run with, the docstring's first paragraph as its
    description."""
    return Parser(prog=prog, description=(doc or "").split("\n\n")[0].strip())


def add_options(ap: argparse.ArgumentParser, run: Callable, *, duration: str | None = None,
                rounds: str | None = None, seed: str = SEED_HELP, out: str = "output folder (created)",
                router: bool | str = False) -> argparse.ArgumentParser:
    """Add the options every tool has (--out, --seed, the config options; --duration and --rounds
    when their help is given), then give every option of `ap` its default from run's signature."""
    ap.add_argument("--out", help=out)
    if duration:
        ap.add_argument("--duration", type=positive, help=duration)
    if rounds:
        ap.add_argument("--rounds", type=positive_int, help=rounds)
    ap.add_argument("--seed", type=int, help=seed)
    config_module.add_arguments(ap, router=router)
    params = inspect.signature(run).parameters
    ap.set_defaults(**{k: list(p.default) if isinstance(p.default, tuple) else p.default  # as argparse gives them
                       for k, p in params.items() if p.default is not p.empty and k != "config"})
    if "config" in params:
        tool_default = {k: v for k, v in params["config"].default.dests().items() if v}
        for action in ap._actions:
            if action.dest in tool_default:  # the help's "(default: $SKYSERVO_..)" is not this tool's
                action.default = tool_default[action.dest]
                action.help = action.help.split(" (default:")[0]
    return ap


def settings(args: argparse.Namespace, run: Callable) -> dict:
    """The parsed command line as run's keywords: the config options as one ConfigOptions."""
    d = vars(args)
    params = inspect.signature(run).parameters
    out = {k: v for k, v in d.items() if k in params and k not in CONFIG_DESTS}
    if "config" in params:
        out["config"] = ConfigOptions.from_dests(d)
    return out


def _plain(v):
    if isinstance(v, Path):
        v = str(v)
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _word(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    s = str(v)
    if os.path.isabs(s) and Path(s).is_relative_to(Path.cwd()):
        return os.path.relpath(s)  # as typed from where it ran
    return s


def environment() -> list[str]:
    """NAME=value of every environment variable the config reads that is set (common.config.load)."""
    return [f"{k}={v}" for k, v in sorted(os.environ.items())
            if v and (k == "SKYSERVO_CONFIG" or k in config_module.ENV_SHORTCUTS or k.startswith("SKYSERVO__"))]


def command(ap: argparse.ArgumentParser, values: dict) -> str:
    """The command line that reproduces a run with these keyword values: the parser's prog and each
    option whose value is not its default, led by the config's environment variables that are set
    (they change the result as much as an option)."""
    values = dict(values)
    if isinstance(values.get("config"), ConfigOptions):
        values.update(values.pop("config").dests())
    argv: list[str] = []
    for a in ap._actions:
        if not a.option_strings or a.help is argparse.SUPPRESS or a.dest not in values:
            continue
        v, default = _plain(values[a.dest]), _plain(a.default)
        if v == default or v is None or v is False or v == []:
            continue
        name = max(a.option_strings, key=len)
        if a.nargs == 0:  # a flag
            argv.append(name)
        elif isinstance(v, list) and a.nargs is None:  # repeated, as --set
            argv += [w for x in v for w in (name, _word(x))]
        elif isinstance(v, list):
            argv += [name, *map(_word, v)]
        else:
            argv += [name, _word(v)]
    return shlex.join(environment() + ap.prog.split() + argv)


def main(ap: argparse.ArgumentParser, run: Callable, argv=None, passed: Callable[[dict], bool] | None = None) -> int:
    """Parse, run, and the exit code: 0, or 1 when passed(result) is false; a mistake a person can fix
    is one line on stderr and exit 2, a failure of the world's exit 1, as in `skyservo`."""
    args = ap.parse_args(argv)

    def run_it() -> int:
        rep = run(**settings(args, run))
        return 0 if passed is None or passed(rep) else 1
    return reported(ap.prog, run_it)


def write(out: str | Path, name: str, rep: dict, plot: Callable[[dict, Path], None] | None = None) -> Path:
    """<out>/<name>.json, and <out>/<name>.png drawn by plot(rep, path); the JSON's path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.json"
    path.write_text(json.dumps(rep, indent=1) + "\n")
    if plot is not None:
        plot(rep, out / f"{name}.png")
    return path


# --- rounds -----------------------------------------------------------------------------------------

def abba(conditions: Sequence[str], rounds: int, measure: Callable[[str, int], dict], desc: str) -> dict:
    """{condition: [measure(condition, round) per round]}, the conditions in their order in even rounds
    and reversed in odd ones (A B, B A, A B, ...): a machine that drifts (load, heat) hurts none."""
    from tqdm import tqdm
    steps = [(r, c) for r in range(rounds) for c in (conditions if r % 2 == 0 else conditions[::-1])]
    runs: dict = {c: [] for c in conditions}
    for r, c in tqdm(steps, desc=desc, unit="run"):
        runs[c].append(measure(c, r))
    return runs


def medians(runs: dict) -> dict:
    """{condition: {key: median over the rounds}}, a round's None left out (None when all are)."""
    out = {}
    for c, rows in runs.items():
        keys = dict.fromkeys(k for r in rows for k in r)
        out[c] = {k: (statistics.median(v) if (v := [r[k] for r in rows if r.get(k) is not None]) else None)
                  for k in keys}
    return out


def ratios(over: dict, under: dict, keys: Sequence[str]) -> dict:
    """{key: over / under, rounded}, None where either is missing or `under` is 0."""
    return {k: round(over[k] / under[k], 3) if over.get(k) is not None and under.get(k) else None for k in keys}


def ratio_bars(values: dict, xlabel: str, title: str, path: Path) -> None:
    """One bar per measurement of a cost ratio (1 = free), red past 1.1: the cost tools' picture."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = [n for n, v in values.items() if v is not None]
    vals = [values[n] for n in names]
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.barh(names, vals, color=["#c44" if v > 1.1 else "#4a4" for v in vals])
    ax.axvline(1.0, color="k", lw=0.8)
    for i, v in enumerate(vals):
        ax.text(v, i, f" {v:.3f}", va="center")
    ax.set_xlabel(xlabel)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
