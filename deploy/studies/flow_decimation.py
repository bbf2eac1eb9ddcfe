"""Does control need the whole flow field? A lockstep flight is recorded as control saw it, then
every frame is replayed through the policy twice from the same state: with the full field and
with the field averaged over k x k blocks (perception.flow_decimate), and the commands compared.

    python -m deploy.studies.flow_decimation --scene scenes/head_on.yaml --k 2 4 [--perception learned]

Writes flow_decimation.json into --out: per k, the share of frames whose command is within 1 % of
every axis's limit, the worst axis's difference (median, p95, max) and the frames the mode changed.
"""
from __future__ import annotations

import copy
import sys
from pathlib import Path

import cv2
import numpy as np
import zenoh
from tqdm import tqdm

from common import config, keys, topics
from common.camera import Intrinsics
from common.messages import DecodeError, FlowField, decode
from common.samples import History
from deploy.args import SCENES, Parser, positive_int
from deploy.bench import harness
from deploy.stack.launcher import Stack
from services.control.inputs import POLICY_DT_S, flow_per_period, observation
from services.control.policy import Policy
from sim_bridge.scene import load_scene

TOPICS = {t: topics.TOPICS[t].type for t in ("mask", "flow", "gps", "attitude", "camera_info", "goal")}


def record(cfg: dict, scene_path: Path, out: Path) -> dict:
    """{topic: {seq: message}} of one lockstep flight (goal: the last one)."""
    got: dict = {t: {} for t in TOPICS}
    with Stack(cfg, scene_path, out) as stack:
        subs = {t: stack.session.declare_subscriber(keys.key(cfg["vehicle"], t), zenoh.handlers.FifoChannel(100000))
                for t in TOPICS}

        def drain():
            for t, sub in subs.items():
                while (s := sub.handler.try_recv()) is not None:
                    try:
                        m = decode(s.payload.to_bytes(), TOPICS[t])
                    except DecodeError:
                        continue
                    got[t][m.header.seq] = m
        stack.fly(load_scene(scene_path), on_done_timeout_s=1800, observer=drain)
        drain()
    return got


def decimate(flow: FlowField, k: int) -> FlowField:
    h, w = flow.data.shape[:2]
    small = cv2.resize(flow.data.astype(np.float32), (w // k, h // k), interpolation=cv2.INTER_AREA)
    return FlowField(header=flow.header, data=small.astype(np.float16), prev_seq=flow.prev_seq, dt_s=flow.dt_s)


def compare(got: dict, ks: list[int], policy_cfg: dict) -> dict:
    info = next(iter(got["camera_info"].values()))
    intr = Intrinsics(info.width, info.height, info.fx, info.fy, info.cx, info.cy)
    cfg = config.section("control.policy", policy_cfg, "config")
    hw, limits = (intr.h, intr.w), np.asarray(cfg.max_speed, float)
    policy = Policy(intr, POLICY_DT_S, cfg)
    goal = next(iter(got["goal"].values()), None)
    g0 = got["gps"][min(got["gps"])]
    origin, attitudes, last = (g0.lat_deg, g0.lon_deg), History(64), None
    diffs = {k: [] for k in ks}
    modes = {k: 0 for k in ks}
    frames = sorted(set(got["mask"]) & set(got["flow"]) & set(got["gps"]) & set(got["attitude"]))
    for seq in tqdm(frames, desc="replay", unit="frame"):
        att = got["attitude"][seq]
        attitudes.add(att)

        def obs_for(flow, seq=seq, att=att, last=last):  # called in this iteration only
            fp, fy = flow_per_period(flow, attitudes, POLICY_DT_S, hw)
            return observation(got["mask"][seq], fp, fy, got["gps"][seq], att, goal, origin, last,
                               flow_dt_s=got["flow"][seq].dt_s)
        # each decimated field from the state the full-field policy is in (a copy: seeded CEM included)
        alts = {k: copy.deepcopy(policy).step(obs_for(decimate(got["flow"][seq], k))) for k in ks}
        ref = policy.step(obs_for(got["flow"][seq]))
        for k, alt in alts.items():
            diffs[k].append(np.abs(alt.command - ref.command) / limits)
            modes[k] += alt.mode != ref.mode
        last = np.asarray(ref.command, float)
    out = {}
    for k in ks:
        d = np.max(np.asarray(diffs[k]), axis=1)  # worst axis, as a fraction of that axis's limit
        out[str(k)] = {"frames": len(d), "within_1pct": round(float(np.mean(d <= 0.01)), 4),
                       "median_pct": round(100 * float(np.median(d)), 3),
                       "p95_pct": round(100 * float(np.percentile(d, 95)), 3),
                       "max_pct": round(100 * float(d.max()), 3), "mode_changes": modes[k],
                       "bytes": int(np.prod(next(iter(got["flow"].values())).data.shape) * 2 // (k * k))}
    return out


def run(*, scene: str = str(SCENES / "head_on.yaml"), k: tuple[int, ...] = (2, 4), perception: str = "learned",
        out: str = "out/flow_decimation", seed: int = 0, config: harness.ConfigOptions = harness.LOCKSTEP) -> dict:
    """Record one flight and replay it per k; flow_decimation.json's content."""
    command = harness.command(parser(), locals())
    cfg = config.load(timing="lockstep", seed=seed)
    cfg["perception"]["mask_backend"] = perception
    out = Path(out)
    res = compare(record(cfg, Path(scene), out), list(k), cfg["control"]["policy"])
    rep = {"command": command, "scene": load_scene(scene).name, "perception": perception, "k": res}
    harness.write(out, "flow_decimation", rep)
    for kk, r in res.items():
        print(f"k={kk} ({r['bytes'] / 1e3:.0f} kB): {r['within_1pct'] * 100:.1f} % of {r['frames']} frames within 1 % "
              f"of every axis's limit; worst axis median {r['median_pct']} %, p95 {r['p95_pct']} %, max "
              f"{r['max_pct']} %; mode changed on {r['mode_changes']} frames")
    return rep


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.studies.flow_decimation", __doc__)
    ap.add_argument("--scene", help="scene file")
    ap.add_argument("--k", type=positive_int, nargs="+", help="block sizes to compare with the full field")
    ap.add_argument("--perception", choices=["oracle", "learned"], help="mask backend")
    return harness.add_options(ap, run)


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
