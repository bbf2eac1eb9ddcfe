"""What `skyservo latency` prints and draws from its latency.json report."""
from __future__ import annotations

from pathlib import Path

from deploy.bench.stages import CHAIN, INCREMENTS

ROWS = CHAIN[1:] + INCREMENTS + ("end_to_end",)
QUANTILES = ("p50_ms", "p95_ms", "p99_ms")


def _stage(rep: dict, name: str) -> dict:
    return rep["end_to_end"] if name == "end_to_end" else rep["stages"].get(name, {})


def _ms(v) -> str:
    return "-" if v is None else f"{v:.1f}"


def table(rep: dict) -> str:
    r = rep["result"]
    flight = (f"partial: {r.get('reason')}" if rep.get("partial") else
              f"success={r.get('success')} collided={r.get('collided')} timeout={r.get('timeout')}")
    lines = [f"{rep['scene']}: {rep['rate_hz']:g} Hz, load {rep['load']}, {rep['perception']} mask, "
             f"{rep['flight_wall_s']:.1f} s of flight ({flight}); load average at start {rep['load_average'][0]}",
             f"{'from camera stamp':<18}{'p50 ms':>9}{'p95 ms':>9}{'p99 ms':>9}{'max ms':>9}{'n':>7}"]
    for name in ROWS:
        if name == INCREMENTS[0]:
            lines.append("increments")
        s = _stage(rep, name)
        lines.append(f"  {name:<16}" + "".join(f"{_ms(s.get(k)):>9}" for k in QUANTILES + ("max_ms",))
                     + f"{s.get('n', 0):>7}")
    silent = [s for s, n in rep["trace_events"].items() if n == 0]
    if silent:
        lines.append(f"no trace events at all from: {', '.join(silent)}")
    lines.append("dropped: " + ", ".join(f"{k} {v}" for k, v in rep["dropped"].items()))
    lines.append("cpu cores: " + ", ".join(f"{k} {_ms(v) if v is None else f'{v:.2f}'}"
                                           for k, v in {**rep["cpu_cores"], **rep["load_cpu_cores"]}.items()))
    lines.append("peak rss MB: " + ", ".join(f"{k} {_ms(v)}" for k, v in rep["rss_mb"].items()))
    h = rep["held_speed"]
    lines.append(f"held speed: median {h['median_mps']} m/s, p10 {h['p10_mps']} m/s (from {h['source']})")
    return "\n".join(lines)


def _ratio(a, b) -> str:
    return "-" if a is None or not b else f"x{a / b:.2f}"


def compare(rep: dict, other: dict, name: str) -> str:
    lines = [f"against {name} ({other.get('command', '?')})",
             f"{'':<18}" + "".join(f"{q[:3] + ' this / then':>26}" for q in QUANTILES)]
    for stage in ROWS:
        a, b = _stage(rep, stage), _stage(other, stage)
        cells = [f"{_ms(a.get(q))} / {_ms(b.get(q))} {_ratio(a.get(q), b.get(q))}" for q in QUANTILES]
        lines.append(f"  {stage:<16}" + "".join(f"{c:>26}" for c in cells))
    return "\n".join(lines)


def plot(rep: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    names = list(ROWS)
    fig, (ax, ah) = plt.subplots(1, 2, figsize=(13, 4.8), gridspec_kw={"width_ratios": [2, 1]})
    x = np.arange(len(names))
    for i, q in enumerate(QUANTILES):
        vals = [_stage(rep, n).get(q) for n in names]
        ax.bar(x + (i - 1) * 0.27, [np.nan if v is None else v for v in vals], 0.27, label=q[:3])
    ax.set_xticks(x, names, rotation=30, ha="right")
    ax.axvline(len(CHAIN) - 1.5, color="0.5", lw=0.8, ls="--")  # cumulative stages | increments
    ax.set_ylabel("ms")
    ax.set_title(f"{rep['scene']} at {rep['rate_hz']:g} Hz, load {rep['load']}: from the camera stamp | increments")
    ax.legend()
    ax.grid(True, axis="y", alpha=0.4)
    e2e = rep["end_to_end_samples_ms"]
    if e2e:
        ah.hist(e2e, bins=40, color="C3")
    else:
        ah.text(0.5, 0.5, "no frame traced end to end", ha="center", transform=ah.transAxes)
    ah.set_xlabel("camera stamp -> applied by the sim [ms]")
    ah.set_ylabel("frames")
    ah.set_title(f"end to end, n = {rep['end_to_end']['n']}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
