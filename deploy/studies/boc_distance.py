"""`python -m deploy.studies.boc_distance`: how well control's estimate of the Building of Concern's
distance, made from flow depth inside the learned mask (the learned mask carries none), matches the
sim's truth, on rendered lockstep flights, like for like.

Each frame control saw is rebuilt exactly as control builds it (services/control/inputs.py) and put
through a Policy, frame after frame, whose `boc_distance_flow` is the estimate (services/control/
boc_range.py: the `range_quantile` of the masked pixels' inverse depth, filtered along the track)
and `boc_sigma` its uncertainty; the truth is the same statistic of the sim's depth image over the
same mask (p >= 0.5): with the default quantile 0.5, the median depth.
Reports the median relative error, the error near 10, 20 and 40 m (within 25 %), the share of
frames with an estimate, how often the truth lies within 2 sigma, and a scatter plot. Writes
boc_distance.json and .png into --out. Lockstep flights.
"""
from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import msgpack
import numpy as np
import zenoh
from tqdm import tqdm

from common import config, keys, topics
from common.camera import Intrinsics
from common.geometry import enu_to_geodetic
from common.messages import (
    DecodeError,
    Goal,
    decode,
    encode,
)
from common.samples import History
from deploy.args import SCENES, Parser
from deploy.bench import harness
from deploy.stack.launcher import Stack
from services.control.inputs import POLICY_DT_S, flow_per_period, observation
from services.control.policy import Policy
from services.perception.rectify import Rectifier
from sim_bridge.scene import load_scene

TOPICS = {t: topics.TOPICS[t].type for t in ("mask", "flow", "gps", "attitude", "depth", "camera_info")}
BINS_M = (10.0, 20.0, 40.0)


class Recorder:
    """Every message of TOPICS by frame number (header.seq), kept for the evaluation afterwards;
    `--keep` stores them (in the one codec) and `--from` reads them back."""

    def __init__(self, session: zenoh.Session | None, vehicle: str):
        self.by_seq: dict[str, dict[int, object]] = {t: {} for t in TOPICS}
        self._subs = [] if session is None else [
            session.declare_subscriber(keys.key(vehicle, t), self._take(t)) for t in TOPICS]

    def _take(self, topic: str):
        def cb(sample):
            self.add(topic, sample.payload.to_bytes())
        return cb

    def add(self, topic: str, payload: bytes) -> None:
        try:
            msg = decode(payload, TOPICS[topic])
        except DecodeError:
            return
        self.by_seq[topic][msg.header.seq] = msg

    def save(self, path: Path) -> None:
        path.write_bytes(msgpack.packb({t: [encode(m) for m in ms.values()] for t, ms in self.by_seq.items()}))

    @classmethod
    def load(cls, path: Path) -> Recorder:
        rec = cls(None, "")
        for topic, payloads in msgpack.unpackb(path.read_bytes()).items():
            for p in payloads:
                rec.add(topic, p)
        return rec


def evaluate(rec: Recorder, scene, cfg: dict) -> list[tuple[float, float | None, float | None]]:
    """(truth m, estimate m or None, its sigma m) per frame with a visible learned mask."""
    info = next(iter(rec.by_seq["camera_info"].values()))
    intr = Intrinsics(info.width, info.height, info.fx, info.fy, info.cx, info.cy)
    policy = Policy(intr, POLICY_DT_S, config.section("control.policy", cfg["control"]["policy"], "config"))
    o = scene.origin
    lat, lon, alt = enu_to_geodetic(scene.goal.position, o.lat, o.lon, o.alt)
    goal = Goal(lat_deg=lat, lon_deg=lon, alt_amsl=alt, radius_m=scene.goal.radius)
    attitudes = History(len(rec.by_seq["attitude"]) + 1)  # once, not per frame
    for a in sorted(rec.by_seq["attitude"].values(), key=lambda a: a.header.stamp_ns):
        attitudes.add(a)
    rect = Rectifier(intr, np.radians(float(cfg["camera"]["tilt_deg"])))
    origin, out = None, []
    for seq in sorted(rec.by_seq["mask"]):
        parts = {t: rec.by_seq[t].get(seq) for t in TOPICS if t != "camera_info"}
        if any(v is None for v in parts.values()):
            continue
        gps, att, mask, flow = parts["gps"], parts["attitude"], parts["mask"], parts["flow"]
        origin = origin or (gps.lat_deg, gps.lon_deg)
        flow_px, flow_yaw = flow_per_period(flow, attitudes, POLICY_DT_S, (intr.h, intr.w))
        obs = observation(mask, flow_px, flow_yaw, gps, att, goal, origin, last_command=None, flow_dt_s=flow.dt_s)
        d = policy.step(obs)
        m = obs.mask >= 0.5
        if m.mean() < policy.cfg.near_min_area:
            continue
        # a body camera's depth, as perception's level view of the frame sees it (perception.rectify)
        level = rect.depth(parts["depth"].data.astype(np.float32), att.roll_rad, att.pitch_rad) \
            if cfg["perception"]["rectify"] else parts["depth"].data.astype(np.float32)
        depth = level[m]
        depth = depth[np.isfinite(depth)]
        if depth.size:  # the statistic the estimate is, over the same mask
            truth = float(np.percentile(depth, 100 * (1 - policy.cfg.range_quantile)))
            out.append((truth, d.diagnostics.get("boc_distance_flow"), d.diagnostics.get("boc_sigma")))
    return out


def summarise(pairs: list[tuple[float, float | None, float | None]]) -> dict:
    got = [(t, e, s) for t, e, s in pairs if e is not None]
    signed = np.array([(e - t) / t for t, e, _ in got])
    rel = np.abs(signed)
    near = {}
    for b in BINS_M:
        sel = [abs(e - t) / t for t, e, _ in got if abs(t - b) <= 0.25 * b]
        near[f"{b:g}m"] = {"median_rel_error": round(float(np.median(sel)), 3) if sel else None, "n": len(sel)}

    stats = dict.fromkeys(("median_rel_error", "p90_rel_error", "median_signed_rel_error", "within_2_sigma"))
    if got:
        stats = {k: round(float(v), 3) for k, v in (
            ("median_rel_error", np.median(rel)), ("p90_rel_error", np.percentile(rel, 90)),
            ("median_signed_rel_error", np.median(signed)),  # < 0: too near
            ("within_2_sigma", np.mean([abs(e - t) <= 2 * s for t, e, s in got])))}
    return {"frames": len(pairs), "with_estimate": len(got),
            "coverage": round(len(got) / len(pairs), 3) if pairs else None, **stats, "near": near}


def plot(pairs, rep: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    got = np.array([(t, e) for t, e, _ in pairs if e is not None])
    fig, ax = plt.subplots(figsize=(5.5, 5))
    if got.size:
        ax.loglog(got[:, 0], got[:, 1], ".", ms=3, alpha=0.5)
    lim = [2, 200]
    ax.plot(lim, lim, "k-", lw=0.8)
    ax.set(xlim=lim, ylim=lim, xlabel="truth: the same quantile of depth over the mask [m]",
           ylabel="estimate from flow [m]")
    ax.set_title(f"BoC distance from flow (learned mask)\nmedian rel. error {rep['median_rel_error']}, "
                 f"coverage {rep['coverage']}, truth within 2 sigma {rep['within_2_sigma']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


DEFAULT_SCENES = (str(SCENES / "head_on.yaml"), str(SCENES / "default.yaml"))


def run(*, scenes: tuple[str, ...] = DEFAULT_SCENES, keep: str | None = None, recorded: str | None = None,
        out: str = "out/boc_distance", seed: int = 0, config: harness.ConfigOptions = harness.LOCKSTEP) -> dict:
    """Fly (or read back, `recorded`) each scene and compare; boc_distance.json's content."""
    command = harness.command(parser(), locals())
    cfg = config.load(timing="lockstep", seed=seed)
    cfg["perception"]["mask_backend"] = "learned"
    cfg["sim"]["truth"] = True  # the depth image is the truth here; the mask stays the learned one
    cfg["sim"]["lockstep_timeout_s"] = 30.0
    per_scene, pairs = {}, []
    with tempfile.TemporaryDirectory(prefix="skyservo-bocd-") as tmp:
        for k, path in enumerate(tqdm(scenes, desc="boc distance", unit="scene")):
            scene = load_scene(path)
            result = {}
            if recorded:
                rec = Recorder.load(Path(recorded) / f"{scene.name}.msgpack")
            else:
                with Stack(cfg, path, Path(tmp) / str(k)) as stack:
                    rec = Recorder(stack.session, cfg["vehicle"])
                    result = stack.fly(scene, on_done_timeout_s=scene.time_limit_s * 20)
                if keep:
                    Path(keep).mkdir(parents=True, exist_ok=True)
                    rec.save(Path(keep) / f"{scene.name}.msgpack")
            got = evaluate(rec, scene, cfg)
            per_scene[scene.name] = {"success": result.get("success"), **summarise(got)}
            pairs += got
    rep = {"command": command, **summarise(pairs), "scenes": per_scene}
    harness.write(out, "boc_distance", rep, lambda rep, path: plot(pairs, rep, path))
    print(json.dumps({k: v for k, v in rep.items() if k != "scenes"}, indent=1))
    for name, s in per_scene.items():
        print(f"  {name}: success {s['success']}, frames {s['frames']}, coverage {s['coverage']}, "
              f"median rel. error {s['median_rel_error']}")
    return rep


def parser(ap: Parser | None = None) -> Parser:
    ap = ap or harness.parser("python -m deploy.studies.boc_distance", __doc__)
    ap.add_argument("--scenes", nargs="+", help="scene files")
    ap.add_argument("--keep", metavar="DIR", help="also store each flight's messages as DIR/<scene>.msgpack")
    ap.add_argument("--from", dest="recorded", metavar="DIR",
                    help="evaluate the flights stored by --keep in DIR again (the scenes' files still needed), "
                         "flying nothing: for trying control.policy settings with --set, e.g. "
                         "--set control.policy.range_quantile=0.75")
    return harness.add_options(ap, run)


def main(argv=None) -> int:
    return harness.main(parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
