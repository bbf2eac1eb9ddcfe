"""`python -m deploy.studies.security_cost`: what TLS, authentication and the access control cost, as ratios
measured in one run. Rounds alternate (ABBA) plain `tcp/` and secure `tls/` (mutual TLS + passwords +
the generated ACL, `skyservo secrets init`), each round flying the same scene twice per mode:
in lockstep (the demo's wall time: every message waits for its answer, so transport shows in full)
and in real time (camera -> command latency, the `skyservo latency` measurement). Writes
security_cost.json and security_cost.png into --out.
"""
from __future__ import annotations

import copy
import sys
import tempfile
import time
from pathlib import Path

from deploy.args import SCENES, Parser, UsageError
from deploy.bench import harness, latency
from deploy.security.secrets import init
from deploy.stack.launcher import Stack
from sim_bridge.scene import load_scene

KEYS = ("wall_s", "flight_wall_s", "image_transport_ms", "end_to_end_median_ms", "end_to_end_p95_ms",
        "cpu_cores_total")


def lockstep_flight(cfg: dict, scene_path: Path, out: Path) -> dict:
    scene = load_scene(scene_path)
    t0 = time.monotonic()
    with Stack(cfg, scene_path, out) as stack:
        result = stack.fly(scene, on_done_timeout_s=scene.time_limit_s * 20)
        stats = stack.stats()
    image_ms = stats.get("perception", {}).get("timings", {}).get("transport.image", {})
    return {"wall_s": round(time.monotonic() - t0, 2), "flight_wall_s": result.get("wall_time_s"),
            "success": result.get("success"), "image_transport_ms": image_ms.get("median_ms")}


def _cell(v, width: int) -> str:
    return f"{'-':>{width}}" if v is None else f"{v:>{width}.3f}"


def run(*, scene: str = str(SCENES / "head_on.yaml"), rounds: int = 2, duration: float = 30.0,
        out: str = "out/security_cost", seed: int = 0,
        config: harness.ConfigOptions = harness.DEFAULT_CONFIG) -> dict:
    """The rounds; security_cost.json's content."""
    command = harness.command(parser(), locals())
    if config.timing:
        raise UsageError(f"--timing {config.timing}: security_cost flies both, lockstep and real time")
    base = config.load(seed=seed)
    base["perception"]["mask_backend"] = "learned"
    name = load_scene(scene).name  # and fail before the first flight on a bad file
    with tempfile.TemporaryDirectory(prefix="skyservo-cost-") as tmp:
        secrets = Path(tmp) / "secrets"
        init(secrets, vehicles=[base["vehicle"]])

        def measure(mode: str, r: int) -> dict:
            cfg = copy.deepcopy(base)
            cfg["timing"]["mode"] = "lockstep"
            if mode == "tls":
                cfg["zenoh"]["secrets"] = str(secrets)
            where = Path(tmp) / f"{mode}{r}"
            got = lockstep_flight(cfg, Path(scene), where / "lockstep")
            rep = latency.run(scene=scene, duration=duration, perception="learned", out=str(where / "realtime"),
                              secure=str(secrets) if mode == "tls" else None, seed=seed, config=config)
            return {**got, "end_to_end_median_ms": rep["end_to_end"].get("p50_ms"),
                    "end_to_end_p95_ms": rep["end_to_end"].get("p95_ms"), "cpu_cores_total": rep["cpu_cores"]["total"]}
        runs = harness.abba(("tcp", "tls"), rounds, measure, "security cost")
    med = harness.medians(runs)
    med = {m: {k: v[k] for k in KEYS} for m, v in med.items()}
    rep = {"command": command, "scene": name, "rounds": rounds, "runs": runs, "median": med,
           "ratio_tls_over_tcp": harness.ratios(med["tls"], med["tcp"], KEYS)}
    harness.write(out, "security_cost", rep, lambda rep, path: harness.ratio_bars(
        rep["ratio_tls_over_tcp"], "tls/ + mTLS + ACL  over  tcp/  (median of the rounds)",
        f"security cost, {rep['rounds']} alternating rounds, {rep['scene']}", path))
    print(f"{'':<24}{'tcp':>10}{'tls+ACL':>10}{'ratio':>8}")
    for k in KEYS:
        print(f"{k:<24}{_cell(med['tcp'][k], 10)}{_cell(med['tls'][k], 10)}{_cell(rep['ratio_tls_over_tcp'][k], 8)}")
    print(f"all flights succeeded: {all(v['success'] for m in runs for v in runs[m])}; written "
          f"{Path(out) / 'security_cost.json'}, {Path(out) / 'security_cost.png'}")
    return rep


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.studies.security_cost", __doc__)
    ap.add_argument("--scene", help="scene file")
    return harness.add_options(ap, run, rounds="alternating rounds (tcp tls, tls tcp, ...)",
                               duration="seconds of each real-time flight")


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
