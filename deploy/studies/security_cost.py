"""`python -m deploy.studies.security_cost`: what TLS, authentication and the access control cost, as ratios
measured in one run. Rounds alternate plain `tcp/` and secure `tls/` (mutual TLS + passwords +
the generated ACL, `skyservo secrets init`), each round flying the same scene twice per mode:
in lockstep (the demo's wall time: every message waits for its answer, so transport shows in full)
and in real time (camera -> command latency, the `skyservo latency` measurement). Writes
security_cost.json and security_cost.png into --out.
"""
from __future__ import annotations

import argparse
import copy
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from tqdm import tqdm

from common import config
from deploy.report import ratio_bars
from deploy.security.secrets import init
from deploy.stack.launcher import Stack
from sim_bridge.scene import load_scene


def lockstep_flight(cfg: dict, scene_path: Path, out: Path) -> dict:
    scene = load_scene(scene_path)
    t0 = time.monotonic()
    with Stack(cfg, scene_path, out) as stack:
        result = stack.fly(scene, on_done_timeout_s=scene.time_limit_s * 20)
        stats = stack.stats()
    image_ms = stats.get("perception", {}).get("timings", {}).get("transport.image", {})
    return {"wall_s": round(time.monotonic() - t0, 2), "flight_wall_s": result.get("wall_time_s"),
            "success": result.get("success"), "image_transport_ms": image_ms.get("median_ms")}


def realtime_latency(cfg: dict, scene_path: Path, out: Path, duration_s: float) -> dict:
    from deploy.bench import latency
    args = argparse.Namespace(scene=str(scene_path), rate=20.0, duration=duration_s, perception="learned", load=0,
                              out=str(out), compare=None, set=[])
    latency.run(args, cfg)
    rep = json.loads((out / "latency.json").read_text())
    return {"end_to_end_median_ms": rep["end_to_end"].get("p50_ms"), "end_to_end_p95_ms":
            rep["end_to_end"].get("p95_ms"), "cpu_cores_total": rep["cpu_cores"]["total"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.studies.security_cost", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="scenes/head_on.yaml")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--duration", type=float, default=30.0, help="seconds of each real-time flight")
    ap.add_argument("--out", default="deploy/benchmark")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = config.load(env={})
    base["perception"]["mask_backend"] = "learned"
    runs = {"tcp": [], "tls": []}
    with tempfile.TemporaryDirectory(prefix="skyservo-cost-") as tmp:
        secrets = Path(tmp) / "secrets"
        init(secrets, vehicles=[base["vehicle"]])
        steps = [(r, m) for r in range(args.rounds) for m in (("tcp", "tls") if r % 2 == 0 else ("tls", "tcp"))]
        for r, mode in tqdm(steps, desc="security cost", unit="mode"):
            cfg = copy.deepcopy(base)
            if mode == "tls":
                cfg["zenoh"]["secrets"] = str(secrets)
            run_dir = Path(tmp) / f"{mode}{r}"
            got = lockstep_flight(copy.deepcopy(cfg), Path(args.scene), run_dir / "lockstep")
            rt = copy.deepcopy(cfg)
            got.update(realtime_latency(rt, Path(args.scene), run_dir / "realtime", args.duration))
            runs[mode].append(got)
    keys = ("wall_s", "flight_wall_s", "image_transport_ms", "end_to_end_median_ms", "end_to_end_p95_ms",
            "cpu_cores_total")
    med = {m: {k: statistics.median(v[k] for v in runs[m] if v[k] is not None) for k in keys} for m in runs}
    rep = {"command": "python -m deploy.studies.security_cost " + " ".join(argv or sys.argv[1:]), "scene": args.scene,
           "rounds": args.rounds, "runs": runs, "median": med,
           "ratio_tls_over_tcp": {k: round(med["tls"][k] / med["tcp"][k], 3) for k in keys if med["tcp"][k]}}
    (out / "security_cost.json").write_text(json.dumps(rep, indent=2) + "\n")
    ratio_bars(rep["ratio_tls_over_tcp"], "tls/ + mTLS + ACL  over  tcp/  (median of the rounds)",
               f"security cost, {rep['rounds']} alternating rounds, {rep['scene']}", out / "security_cost.png")
    print(f"{'':<24}{'tcp':>10}{'tls+ACL':>10}{'ratio':>8}")
    for k in keys:
        print(f"{k:<24}{med['tcp'][k]:>10.3f}{med['tls'][k]:>10.3f}{rep['ratio_tls_over_tcp'].get(k, 0):>8.3f}")
    print(f"all flights succeeded: {all(v['success'] for m in runs for v in runs[m])}; written "
          f"{out / 'security_cost.json'}, {out / 'security_cost.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
