"""Per-topic bandwidth of a real flight: payload bytes per second on every key of one vehicle.

    python -m deploy.studies.bandwidth [--scene scenes/default.yaml] [--timing realtime] [--out out/bandwidth]
    python -m deploy.studies.bandwidth --router tcp/HOST:7447 --vehicle-id uav1 --duration 30   # a running stack

Without --router it starts a Stack (router + the four services, as `skyservo demo` does), flies the
scene and counts; with --router it only listens to a stack that runs elsewhere for --duration s.
A subscriber on skyservo/<vehicle>/** counts each sample's payload (+ attachment) bytes per key
while the episode runs; bandwidth.json and a Markdown table go to --out. Zenoh's own framing
(a few tens of bytes per message) is not counted.
"""
from __future__ import annotations

import argparse
import collections
import json
import sys
import threading
import time
from pathlib import Path

from common import config, keys, topics

ROOT = Path(__file__).resolve().parents[2]


class Counter:
    def __init__(self):
        self.lock = threading.Lock()
        self.bytes = collections.Counter()
        self.msgs = collections.Counter()
        self.on = False

    def __call__(self, sample) -> None:
        if not self.on:
            return
        n = len(sample.payload.to_bytes()) + (len(sample.attachment.to_bytes()) if sample.attachment is not None else 0)
        k = str(sample.key_expr)
        with self.lock:
            self.bytes[k] += n
            self.msgs[k] += 1


def topic_of(key: str, vehicle: str) -> str:
    rest = key.removeprefix(f"{keys.ROOT}/{vehicle}/")
    return topics.BY_KEY.get(rest, rest)


def table(counter: Counter, seconds: float, vehicle: str, rate_hz: float) -> list[dict]:
    rows = []
    for k, b in counter.bytes.items():
        n = counter.msgs[k]
        rows.append({"topic": topic_of(k, vehicle), "key": k, "msgs_per_s": round(n / seconds, 2),
                     "bytes_per_msg": round(b / n), "bytes_per_s": round(b / seconds),
                     f"bytes_per_s_at_{rate_hz:g}hz": round(b / n * rate_hz) if n / seconds > 0.5 * rate_hz else None})
    return sorted(rows, key=lambda r: -r["bytes_per_s"])


def markdown(rows: list[dict], seconds: float, rate_hz: float, what: str) -> str:
    lines = [f"Per-topic payload bandwidth, {what}, {seconds:.1f} s counted", "",
             "| topic | msgs/s | bytes/msg | bytes/s | kB/s |", "|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['topic']} | {r['msgs_per_s']:g} | {r['bytes_per_msg']} | {r['bytes_per_s']} | "
                     f"{r['bytes_per_s'] / 1000:.1f} |")
    total = sum(r["bytes_per_s"] for r in rows)
    lines.append(f"| **total** | | | {total} | {total / 1000:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.studies.bandwidth", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default=str(ROOT / "scenes" / "default.yaml"))
    ap.add_argument("--out", default="out/bandwidth")
    ap.add_argument("--duration", type=float, default=30.0, help="with --router: seconds to listen")
    config.add_arguments(ap, router="a running stack's router (default: start a stack and fly --scene)")
    args = ap.parse_args(argv)
    if args.timing is None:
        args.timing = "realtime"
    cfg = config.from_args(args)
    rate = 1.0 / float(cfg["timing"]["frame_period_s"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    counter = Counter()
    sel = f"{keys.ROOT}/{cfg['vehicle']}/**"
    if args.router:
        from common.bus import open_session
        with open_session(cfg) as s:
            sub = s.declare_subscriber(sel, counter)
            counter.on = True
            t0 = time.monotonic()
            time.sleep(args.duration)
            counter.on = False
            seconds = time.monotonic() - t0
            sub.undeclare()
        what = f"listening on {args.router}"
        result = None
    else:
        from deploy.stack.launcher import Stack
        from sim_bridge.scene import load_scene
        scene = load_scene(args.scene)
        with Stack(cfg, args.scene, out) as stack:
            sub = stack.session.declare_subscriber(sel, counter)
            stack.begin(scene)
            counter.on = True
            t0 = time.monotonic()
            result = stack.wait_done(900)
            counter.on = False
            seconds = time.monotonic() - t0
            sub.undeclare()
        what = (f"{scene.name} flown in {cfg['timing']['mode']} at {rate:g} Hz, "
                f"{cfg['perception']['mask_backend']} mask "
                f"(success {result['success']})")
    rows = table(counter, seconds, cfg["vehicle"], rate)
    md = markdown(rows, seconds, rate, what)
    (out / "bandwidth.json").write_text(json.dumps({"what": what, "seconds": seconds, "rate_hz": rate, "topics": rows,
                                                    "result": result}, indent=2) + "\n")
    (out / "bandwidth.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
