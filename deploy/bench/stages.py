"""The stage chain of one frame through the stack, and the per-frame analysis of its traces: what
`skyservo latency` measures (deploy/bench/latency.py) and reports (latency_report.py).

Every service traces when a frame passed it (common.log.Counters.trace, wall-clock ns); the traces
are joined by frame seq: camera -> flow -> mask -> command -> setpoint -> applied.
"""
from __future__ import annotations

import numpy as np

CHAIN = ("camera", "flow", "mask", "command", "setpoint", "applied")
INCREMENTS = ("perception", "control", "vehicle_io", "sim_apply")
STAGES = CHAIN[1:] + INCREMENTS
FRAME_DROPS = {"sim_bridge": ("camera_late",), "perception": ("dropped.image",),
               "control": ("dropped.frames", "unpaired.mask", "unpaired.flow"), "vehicle_io": ("superseded",),
               "router": ()}


def first_events(stats: dict) -> dict[str, dict[int, int]]:
    """{stage: {seq: t_ns}} from Stack.stats(trace=True). The earliest event per frame wins: the
    sim flies a setpoint for several frames and vehicle_io may send one twice, but the latency is
    when it first got there."""
    ev: dict[str, dict[int, int]] = {s: {} for s in CHAIN}
    for svc in stats.values():
        for stage, rows in (svc.get("trace") or {}).items():
            d = ev.setdefault(stage, {})
            for seq, t in rows:
                if seq not in d or t < d[seq]:
                    d[seq] = int(t)
    return ev


def frames(ev: dict[str, dict[int, int]]) -> dict[int, dict[str, int]]:
    """Per camera frame, the stages it passed in chain order, up to the first one it missed: a
    setpoint for a frame whose command nobody traced is not that frame's answer."""
    out = {}
    for seq in sorted(ev["camera"]):
        f = {"camera": ev["camera"][seq]}
        for stage in CHAIN[1:]:
            t = ev.get(stage, {}).get(seq)
            if t is None:
                break
            f[stage] = t
        out[seq] = f
    return out


def latencies_ms(fr: dict[int, dict[str, int]]) -> dict[str, list[float]]:
    """Cumulative stages (event - camera stamp), the four increments and end_to_end, per frame."""
    out: dict[str, list[float]] = {k: [] for k in STAGES + ("end_to_end",)}
    for f in fr.values():
        cam = f["camera"]
        for s in CHAIN[1:]:
            if s in f:
                out[s].append((f[s] - cam) / 1e6)
        if "mask" not in f:
            continue
        perceived = max(f["flow"], f["mask"])  # control needs both
        out["perception"].append((perceived - cam) / 1e6)
        prev = perceived
        for name, stage in (("control", "command"), ("vehicle_io", "setpoint"), ("sim_apply", "applied")):
            if stage not in f:
                break
            out[name].append((f[stage] - prev) / 1e6)
            prev = f[stage]
        if "applied" in f:
            out["end_to_end"].append((f["applied"] - cam) / 1e6)
    return out


def summary(ms: list[float]) -> dict:
    if not ms:
        return {"p50_ms": None, "p95_ms": None, "p99_ms": None, "max_ms": None, "n": 0}
    p50, p95, p99 = (round(float(v), 3) for v in np.percentile(ms, [50, 95, 99]))
    return {"p50_ms": p50, "p95_ms": p95, "p99_ms": p99, "max_ms": round(float(max(ms)), 3), "n": len(ms)}


def dropped(fr: dict[int, dict[str, int]]) -> dict[str, int]:
    """Frames that reached the previous stage but not this one. Only frames older than the newest
    one through the stage count: those still in flight when the trace was read are not lost."""
    out = {}
    for prev, stage in zip(CHAIN, CHAIN[1:], strict=False):
        last = max((s for s, f in fr.items() if stage in f), default=-1)
        out[stage] = sum(1 for s, f in fr.items() if prev in f and stage not in f and s < last)
    return out


def analyze(stats: dict) -> dict:
    ev = first_events(stats)
    fr = frames(ev)
    lat = latencies_ms(fr)
    drops = dropped(fr)
    counters = {f"{svc}.{k}": v for svc, d in sorted(stats.items()) for k, v in d.get("counters", {}).items()
                if k.startswith("dropped.") or k in FRAME_DROPS.get(svc, ())}
    # frames the services let go themselves; a sensor inbox keeping only its newest fix is by design
    drops["counters"] = sum(v for k, v in counters.items()
                            if k.split(".", 1)[1] in FRAME_DROPS.get(k.split(".")[0], ()))
    return {"end_to_end": summary(lat["end_to_end"]), "stages": {s: summary(lat[s]) for s in STAGES},
            "dropped": drops, "dropped_counters": counters,
            "trace_events": {s: len(ev.get(s, {})) for s in CHAIN},
            "end_to_end_samples_ms": [round(v, 2) for v in lat["end_to_end"]]}
