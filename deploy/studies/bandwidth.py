"""Per-topic bandwidth of a real flight: payload bytes per second on every key of one vehicle.

    python -m deploy.studies.bandwidth [--scene scenes/default.yaml] [--timing realtime] [--out out/bandwidth]
    python -m deploy.studies.bandwidth --router tcp/HOST:7447 --vehicle-id uav1 --duration 30   # a running stack

Without --router it starts a Stack (router + the four services, as `skyservo demo` does), flies the
scene and counts; with --router it only listens to a stack that runs elsewhere for --duration s.
A subscriber on skyservo/<vehicle>/** counts each sample's payload (+ attachment) bytes per key
while the episode runs; bandwidth.json and a Markdown table, bandwidth.md, go to --out. Zenoh's own framing
(a few tens of bytes per message) is not counted.
"""
from __future__ import annotations

import collections
import sys
import threading
import time

from common import keys, topics
from deploy.args import DEFAULT_SCENE, Parser, out_dir
from deploy.bench import harness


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
    lines += [f"| {r['topic']} | {r['msgs_per_s']:g} | {r['bytes_per_msg']} | {r['bytes_per_s']} | "
              f"{r['bytes_per_s'] / 1000:.1f} |" for r in rows]
    total = sum(r["bytes_per_s"] for r in rows)
    lines.append(f"| **total** | | | {total} | {total / 1000:.1f} |")
    return "\n".join(lines) + "\n"


def run(*, scene: str = str(DEFAULT_SCENE), duration: float = 30.0, out: str = "out/bandwidth",
        seed: int = 0, config: harness.ConfigOptions = harness.REALTIME) -> dict:
    """Count a flight (or, with config.router, a running stack); bandwidth.json's content."""
    command = harness.command(parser(), locals())
    cfg = config.load(seed=seed)
    rate = 1.0 / float(cfg["timing"]["frame_period_s"])
    out = out_dir(out)
    counter = Counter()
    sel = f"{keys.ROOT}/{cfg['vehicle']}/**"
    if config.router:
        from common.bus import open_session
        with open_session(cfg) as s:
            sub = s.declare_subscriber(sel, counter)
            counter.on = True
            t0 = time.monotonic()
            time.sleep(duration)
            counter.on = False
            seconds = time.monotonic() - t0
            sub.undeclare()
        what = f"listening on {config.router}"
        result = None
    else:
        from deploy.stack.launcher import Stack
        from sim_bridge.scene import load_scene
        scene_file = load_scene(scene)
        with Stack(cfg, scene, out) as stack:
            sub = stack.session.declare_subscriber(sel, counter)
            stack.begin(scene_file)
            counter.on = True
            t0 = time.monotonic()
            result = stack.wait_done(900)
            counter.on = False
            seconds = time.monotonic() - t0
            sub.undeclare()
        what = (f"{scene_file.name} flown in {cfg['timing']['mode']} at {rate:g} Hz, "
                f"{cfg['perception']['mask_backend']} mask "
                f"(success {result['success']})")
    rows = table(counter, seconds, cfg["vehicle"], rate)
    md = markdown(rows, seconds, rate, what)
    rep = {"command": command, "what": what, "seconds": seconds, "rate_hz": rate, "topics": rows, "result": result}
    harness.write(out, "bandwidth", rep)
    (out / "bandwidth.md").write_text(md)
    print(md)
    return rep


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.studies.bandwidth", __doc__)
    ap.add_argument("--scene", help="scene file (without --router)")
    return harness.add_options(ap, run, duration="with --router: seconds to listen",
                               router="a running stack's router (default: start a stack and fly --scene)")


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
