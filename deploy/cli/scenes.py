"""`skyservo scenes generate|check`: random solvable scenes, and the solvability check.

Wire into the main CLI with:

    from deploy.cli.scenes import add_parser, run
    add_parser(subparsers)          # adds "scenes"; args.func is not set, dispatch on args.cmd == "scenes"
    ... return run(args)
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from sim_bridge.scene import scene_files


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `scenes` command (subcommands generate, check) to an argparse subparsers object."""
    p = subparsers.add_parser("scenes", help="generate random solvable scenes, or check scene files are solvable",
                              description="Random solvable scenes, and the solvability check (a grid planner over "
                              "the building footprints at flight altitude: is there a corridor at least "
                              "--min-width m wide from start to goal?).")
    sub = p.add_subparsers(dest="scenes_cmd", required=True)
    g = sub.add_parser("generate", help="write N random scenes (each checked solvable) to DIR")
    g.add_argument("--n", type=int, required=True, help="number of scenes (required)")
    g.add_argument("--seed", type=int, default=0, help="the same seed gives the same scenes (default: %(default)s)")
    g.add_argument("--out", required=True, help="output folder (created; required); files gen_<seed>_<k>.yaml")
    from sim_bridge.scenegen import KINDS
    g.add_argument("--family", "--kind", dest="family", choices=KINDS, default="mixed",
                   help="campus: 1-4 tall buildings; urban: 6-15 blocks of 20-80 m; mixed: either, by scene; "
                   "wall, slot, slalom, grid, behind_goal, thin_towers, rotated_slab, side_by_side: the harder "
                   "families (docs/benchmarks.md) (default: %(default)s)")
    c = sub.add_parser("check", help="check scene files (or folders of them) are solvable; exit 1 if any is not")
    c.add_argument("paths", nargs="+", metavar="PATH", help="scene file (.yaml/.yml/.json) or folder of them")
    c.add_argument("--min-width", type=float, default=10.0, help="corridor width in m (default: %(default)s)")
    c.add_argument("--cell", type=float, default=1.0, help="grid cell in m (default: %(default)s)")
    return p


def _generate(args) -> int:
    from tqdm import tqdm

    from sim_bridge.scenegen import generate_one, write
    if args.n < 0:
        print(f"skyservo scenes generate: --n must be >= 0, got {args.n}", file=sys.stderr)
        return 2
    try:
        Path(args.out).mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"skyservo scenes generate: --out {args.out}: cannot create it ({e.strerror or e})", file=sys.stderr)
        return 2
    scenes = []
    for k in tqdm(range(args.n), desc="scenes", unit="scene"):
        scenes.extend(generate_one(args.seed, k, args.family))
    paths = write(scenes, args.out)
    print(f"wrote {len(paths)} scenes to {args.out}")
    return 0


def _check(args) -> int:
    from sim_bridge.solvable import check_path
    for name, v in (("--min-width", args.min_width), ("--cell", args.cell)):
        if not (math.isfinite(v) and v > 0):
            print(f"skyservo scenes check: {name} must be a positive number of metres, got {v:g}", file=sys.stderr)
            return 2
    files = scene_files(args.paths)
    if not files:
        print(f"skyservo scenes check: no scene files (.yaml, .yml, .json) in {' '.join(args.paths)}", file=sys.stderr)
        return 2
    bad = 0
    for f in files:
        r = check_path(f, min_width_m=args.min_width, cell_m=args.cell)
        length = f"{r.path_length_m:7.1f} m" if r.path_length_m is not None else "      - m"
        reason = " ".join(r.reason.split())  # one line per scene, even for multi-line parser errors
        print(f"{'OK  ' if r.ok else 'FAIL'} {length}  {f}: {reason}")
        bad += not r.ok
    print(f"{len(files) - bad}/{len(files)} solvable (corridor >= {args.min_width:g} m)")
    return 1 if bad else 0


def run(args) -> int:
    """Run a parsed `scenes` command; returns the exit code."""
    if args.scenes_cmd == "generate":
        return _generate(args)
    if args.scenes_cmd == "check":
        return _check(args)
    raise SystemExit(f"scenes: unknown subcommand {args.scenes_cmd!r}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="skyservo")
    add_parser(ap.add_subparsers(dest="cmd", required=True))
    return run(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
